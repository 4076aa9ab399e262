/*
 * fmi3.c - the FMI 3.0 API (Model Exchange and Co-Simulation) as a thin
 * layer over runtime.c.  Compiled into the FMI 3.0 binaries only.
 * Scheduled Execution, clocks, configuration mode, arrays and the variable
 * types the models do not have (everything but Float64, Int32 and Boolean)
 * return an error with a log message.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "runtime.h"

typedef struct {
    RtInstance *rt;
    fmi3LogMessageCallback log;
    fmi3InstanceEnvironment env;
} Fmi3Instance;

#define INSTANCE(inst)                                                                       \
    RtInstance *I;                                                                           \
    if (!(inst)) return fmi3Error;                                                           \
    I = ((Fmi3Instance *)(inst))->rt

#define ST(x) ((fmi3Status)(x))

static void fmi3_log(void *env, const char *name, RtStatus status, const char *category,
                     const char *message)
{
    const Fmi3Instance *w = (const Fmi3Instance *)env;
    (void)name;
    if (w && w->log) w->log(w->env, (fmi3Status)status, category, message);
}

static fmi3Instance instantiate(const char *fn, RtInterface kind, fmi3String instanceName,
                                fmi3String token, fmi3Boolean loggingOn,
                                fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage)
{
    Fmi3Instance *w = (Fmi3Instance *)calloc(1, sizeof *w);
    if (!w) return NULL;
    w->log = logMessage;
    w->env = env;
    w->rt = rt_instantiate(fn, RT_FMI3, kind, instanceName, token, fmi3_log, w, loggingOn,
                           calloc, free);
    if (!w->rt) {
        free(w);
        return NULL;
    }
    return w;
}

/* nValues must equal nValueReferences: the models have scalar variables only */
static RtStatus check_scalar(RtInstance *I, const char *fn, size_t nvr, size_t nvalues)
{
    if (nvr == nvalues) return RT_OK;
    rt_log(I, RT_ERROR, RT_LOG_STATUS_ERROR,
           "%s: nValues = %zu differs from nValueReferences = %zu (no array variables)", fn,
           nvalues, nvr);
    return RT_ERROR;
}

static fmi3Status no_such_type(fmi3Instance inst, const char *fn, const char *type,
                               const fmi3ValueReference vr[], size_t nvr)
{
    INSTANCE(inst);
    if (nvr == 0) return fmi3OK;
    if (!vr) return ST(rt_check_ptr(I, fn, vr, "valueReferences"));
    rt_log(I, RT_ERROR, RT_LOG_STATUS_ERROR, "%s: the model has no %s variables (vr %u)", fn,
           type, vr[0]);
    return fmi3Error;
}

static fmi3Status unsupported(fmi3Instance inst, const char *fn, const char *why)
{
    INSTANCE(inst);
    return ST(rt_unsupported(I, fn, why));
}

/* ---- common functions ---------------------------------------------------- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    INSTANCE(instance);
    return ST(rt_set_debug_logging(I, __func__, loggingOn, nCategories,
                                   (const char *const *)categories));
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)resourcePath;
    (void)visible;
    return instantiate(__func__, RT_MODEL_EXCHANGE, instanceName, instantiationToken, loggingOn,
                       instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate)
{
    Fmi3Instance *w;
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed; /* the FMU never returns early */
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    w = (Fmi3Instance *)instantiate(__func__, RT_CO_SIMULATION, instanceName, instantiationToken,
                                    loggingOn, instanceEnvironment, logMessage);
    if (w) w->rt->event_mode_used = eventModeUsed;
    return w;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: Scheduled Execution is not supported");
    (void)instanceName;
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance)
{
    Fmi3Instance *w = (Fmi3Instance *)instance;
    if (!w) return;
    rt_free(w->rt);
    free(w);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    INSTANCE(instance);
    if (rt_check_state(I, __func__, RT_S_INST)) return fmi3Error;
    if (rt_setup_experiment(I, __func__, toleranceDefined, tolerance, startTime,
                            stopTimeDefined, stopTime))
        return fmi3Error;
    return ST(rt_enter_initialization_mode(I, __func__));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    INSTANCE(instance);
    return ST(rt_exit_initialization_mode(I, __func__));
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    INSTANCE(instance);
    return ST(rt_enter_event_mode(I, __func__));
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    INSTANCE(instance);
    return ST(rt_terminate(I, __func__));
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    INSTANCE(instance);
    return ST(rt_reset(I, __func__));
}

/* ---- getting and setting variable values ---------------------------------- */

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    INSTANCE(instance);
    if (check_scalar(I, __func__, nValueReferences, nValues)) return fmi3Error;
    return ST(rt_get_real(I, __func__, valueReferences, nValueReferences, values));
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues)
{
    INSTANCE(instance);
    if (check_scalar(I, __func__, nValueReferences, nValues)) return fmi3Error;
    return ST(rt_get_integer(I, __func__, valueReferences, nValueReferences, values));
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues)
{
    INSTANCE(instance);
    if (check_scalar(I, __func__, nValueReferences, nValues)) return fmi3Error;
    return ST(rt_get_boolean(I, __func__, valueReferences, nValueReferences, values, NULL));
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    INSTANCE(instance);
    if (check_scalar(I, __func__, nValueReferences, nValues)) return fmi3Error;
    return ST(rt_set_real(I, __func__, valueReferences, nValueReferences, values));
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues)
{
    INSTANCE(instance);
    if (check_scalar(I, __func__, nValueReferences, nValues)) return fmi3Error;
    return ST(rt_set_integer(I, __func__, valueReferences, nValueReferences, values));
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues)
{
    INSTANCE(instance);
    if (check_scalar(I, __func__, nValueReferences, nValues)) return fmi3Error;
    return ST(rt_set_boolean(I, __func__, valueReferences, nValueReferences, values, NULL));
}

/* types the models never have */
#define NO_TYPE_GET(FN, T, NAME)                                                             \
    fmi3Status FN(fmi3Instance instance, const fmi3ValueReference valueReferences[],         \
                  size_t nValueReferences, T values[], size_t nValues)                       \
    {                                                                                        \
        (void)values;                                                                        \
        (void)nValues;                                                                       \
        return no_such_type(instance, #FN, NAME, valueReferences, nValueReferences);         \
    }
#define NO_TYPE_SET(FN, T, NAME)                                                             \
    fmi3Status FN(fmi3Instance instance, const fmi3ValueReference valueReferences[],         \
                  size_t nValueReferences, const T values[], size_t nValues)                 \
    {                                                                                        \
        (void)values;                                                                        \
        (void)nValues;                                                                       \
        return no_such_type(instance, #FN, NAME, valueReferences, nValueReferences);         \
    }

NO_TYPE_GET(fmi3GetFloat32, fmi3Float32, "Float32")
NO_TYPE_GET(fmi3GetInt8, fmi3Int8, "Int8")
NO_TYPE_GET(fmi3GetUInt8, fmi3UInt8, "UInt8")
NO_TYPE_GET(fmi3GetInt16, fmi3Int16, "Int16")
NO_TYPE_GET(fmi3GetUInt16, fmi3UInt16, "UInt16")
NO_TYPE_GET(fmi3GetUInt32, fmi3UInt32, "UInt32")
NO_TYPE_GET(fmi3GetInt64, fmi3Int64, "Int64")
NO_TYPE_GET(fmi3GetUInt64, fmi3UInt64, "UInt64")
NO_TYPE_GET(fmi3GetString, fmi3String, "String")
NO_TYPE_SET(fmi3SetFloat32, fmi3Float32, "Float32")
NO_TYPE_SET(fmi3SetInt8, fmi3Int8, "Int8")
NO_TYPE_SET(fmi3SetUInt8, fmi3UInt8, "UInt8")
NO_TYPE_SET(fmi3SetInt16, fmi3Int16, "Int16")
NO_TYPE_SET(fmi3SetUInt16, fmi3UInt16, "UInt16")
NO_TYPE_SET(fmi3SetUInt32, fmi3UInt32, "UInt32")
NO_TYPE_SET(fmi3SetInt64, fmi3Int64, "Int64")
NO_TYPE_SET(fmi3SetUInt64, fmi3UInt64, "UInt64")
NO_TYPE_SET(fmi3SetString, fmi3String, "String")

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues)
{
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return no_such_type(instance, __func__, "Binary", valueReferences, nValueReferences);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues)
{
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return no_such_type(instance, __func__, "Binary", valueReferences, nValueReferences);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[])
{
    (void)values;
    return no_such_type(instance, __func__, "Clock", valueReferences, nValueReferences);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[])
{
    (void)values;
    return no_such_type(instance, __func__, "Clock", valueReferences, nValueReferences);
}

/* ---- variable dependencies --------------------------------------------------- */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference;
    (void)nDependencies;
    return unsupported(instance, __func__, "dependencies are given in the modelDescription.xml");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies)
{
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    return unsupported(instance, __func__, "dependencies are given in the modelDescription.xml");
}

/* ---- FMU state --------------------------------------------------------------- */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    INSTANCE(instance);
    return ST(rt_get_fmu_state(I, __func__, FMUState));
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    INSTANCE(instance);
    return ST(rt_set_fmu_state(I, __func__, FMUState));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    INSTANCE(instance);
    return ST(rt_free_fmu_state(I, __func__, FMUState));
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState,
                                      size_t *size)
{
    INSTANCE(instance);
    return ST(rt_serialized_size(I, __func__, FMUState, size));
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size)
{
    INSTANCE(instance);
    return ST(rt_serialize(I, __func__, FMUState, serializedState, size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState)
{
    INSTANCE(instance);
    return ST(rt_deserialize(I, __func__, serializedState, size, FMUState));
}

/* ---- derivatives --------------------------------------------------------------- */

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity)
{
    INSTANCE(instance);
    if (check_scalar(I, __func__, nKnowns, nSeed) ||
        check_scalar(I, __func__, nUnknowns, nSensitivity))
        return fmi3Error;
    return ST(rt_directional_derivative(I, __func__, unknowns, nUnknowns, knowns, nKnowns, seed,
                                        sensitivity));
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity)
{
    INSTANCE(instance);
    if (check_scalar(I, __func__, nUnknowns, nSeed) ||
        check_scalar(I, __func__, nKnowns, nSensitivity))
        return fmi3Error;
    return ST(rt_adjoint_derivative(I, __func__, unknowns, nUnknowns, knowns, nKnowns, seed,
                                    sensitivity));
}

/* ---- configuration mode, clocks ------------------------------------------------ */

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    return unsupported(instance, __func__, "the model has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    return unsupported(instance, __func__, "the model has no structural parameters");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    (void)qualifiers;
    return unsupported(instance, __func__, "the model has no clocks");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    (void)qualifiers;
    return unsupported(instance, __func__, "the model has no clocks");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    return unsupported(instance, __func__, "the model has no clocks");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return unsupported(instance, __func__, "the model has no clocks");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    return unsupported(instance, __func__, "the model has no clocks");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return unsupported(instance, __func__, "the model has no clocks");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)shifts;
    return unsupported(instance, __func__, "the model has no clocks");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[])
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    return unsupported(instance, __func__, "the model has no clocks");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    return unsupported(instance, __func__, "the model has no clocks");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime)
{
    bool changed = false;
    RtStatus s;
    INSTANCE(instance);
    if (!discreteStatesNeedUpdate || !terminateSimulation || !nominalsOfContinuousStatesChanged ||
        !valuesOfContinuousStatesChanged || !nextEventTimeDefined || !nextEventTime)
        return ST(rt_check_ptr(I, __func__, NULL, "(an output flag)"));
    s = rt_update_discrete_states(I, __func__, &changed);
    if (s != RT_OK) return ST(s);
    *discreteStatesNeedUpdate = false;
    *terminateSimulation = false;
    *nominalsOfContinuousStatesChanged = false;
    *valuesOfContinuousStatesChanged = changed;
    *nextEventTime = 0.0;
    *nextEventTimeDefined = rt_next_event_time(I, nextEventTime);
    return fmi3OK;
}

/* ---- Model Exchange ---------------------------------------------------------- */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    INSTANCE(instance);
    return ST(rt_enter_continuous_time_mode(I, __func__));
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation)
{
    INSTANCE(instance);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (rt_check_ptr(I, __func__, enterEventMode, "enterEventMode") ||
        rt_check_ptr(I, __func__, terminateSimulation, "terminateSimulation"))
        return fmi3Error;
    return ST(rt_completed_integrator_step(I, __func__, enterEventMode, terminateSimulation));
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    INSTANCE(instance);
    return ST(rt_set_time(I, __func__, time));
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    INSTANCE(instance);
    return ST(rt_set_continuous_states(I, __func__, continuousStates, nContinuousStates));
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates)
{
    INSTANCE(instance);
    return ST(rt_get_derivatives(I, __func__, derivatives, nContinuousStates));
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators)
{
    INSTANCE(instance);
    return ST(rt_get_event_indicators(I, __func__, eventIndicators, nEventIndicators));
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    INSTANCE(instance);
    return ST(rt_get_continuous_states(I, __func__, continuousStates, nContinuousStates));
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates)
{
    INSTANCE(instance);
    return ST(rt_get_nominals(I, __func__, nominals, nContinuousStates));
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    INSTANCE(instance);
    if (rt_check_ptr(I, __func__, nEventIndicators, "nEventIndicators")) return fmi3Error;
    *nEventIndicators = model_info.n_event_indicators;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    INSTANCE(instance);
    if (rt_check_ptr(I, __func__, nContinuousStates, "nContinuousStates")) return fmi3Error;
    *nContinuousStates = model_info.n_states;
    return fmi3OK;
}

/* ---- Co-Simulation ----------------------------------------------------------- */

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    INSTANCE(instance);
    return ST(rt_enter_step_mode(I, __func__));
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues)
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)orders;
    (void)values;
    (void)nValues;
    return unsupported(instance, __func__, "maxOutputDerivativeOrder is 0");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    RtStatus s;
    INSTANCE(instance);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (rt_check_ptr(I, __func__, eventHandlingNeeded, "eventHandlingNeeded") ||
        rt_check_ptr(I, __func__, terminateSimulation, "terminateSimulation") ||
        rt_check_ptr(I, __func__, earlyReturn, "earlyReturn") ||
        rt_check_ptr(I, __func__, lastSuccessfulTime, "lastSuccessfulTime"))
        return fmi3Error;
    s = rt_do_step(I, __func__, currentCommunicationPoint, communicationStepSize);
    *eventHandlingNeeded = false;
    *terminateSimulation = false;
    *earlyReturn = false;
    *lastSuccessfulTime = I->last_successful_time;
    return ST(s);
}

/* ---- Scheduled Execution ---------------------------------------------------- */

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference;
    (void)activationTime;
    return unsupported(instance, __func__, "Scheduled Execution is not supported");
}
