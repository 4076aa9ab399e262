/*
 * fmi2.c - the FMI 2.0 API (Model Exchange and Co-Simulation) as a thin
 * layer over runtime.c.  Compiled into the FMI 2.0 binaries only.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "runtime.h"

/* the FMI 2.0 scalar types must match the runtime's */
typedef char fmi2_integer_is_int32[sizeof(fmi2Integer) == sizeof(int32_t) ? 1 : -1];
typedef char fmi2_vr_is_uint32[sizeof(fmi2ValueReference) == sizeof(uint32_t) ? 1 : -1];

typedef struct {
    RtInstance *rt;
    fmi2CallbackFunctions cb;
} Fmi2Instance;

#define INSTANCE(c)                                                                          \
    RtInstance *I;                                                                           \
    if (!(c)) return fmi2Error;                                                              \
    I = ((Fmi2Instance *)(c))->rt

#define ST(x) ((fmi2Status)(x))
#define VR(vr) ((const uint32_t *)(vr))

/* The fmi2 logger takes a printf format: pass the message with '%' escaped. */
static void fmi2_log(void *env, const char *name, RtStatus status, const char *category,
                     const char *message)
{
    const Fmi2Instance *w = (const Fmi2Instance *)env;
    char buf[4200];
    size_t k = 0;
    const char *p;
    if (!w || !w->cb.logger) return;
    for (p = message; *p && k + 2 < sizeof buf; p++) {
        if (*p == '%') buf[k++] = '%';
        buf[k++] = *p;
    }
    buf[k] = '\0';
    w->cb.logger(w->cb.componentEnvironment, name, (fmi2Status)status, category, buf);
}

/* ---- common functions ---------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    INSTANCE(c);
    return ST(rt_set_debug_logging(I, __func__, loggingOn != fmi2False, nCategories,
                                   (const char *const *)categories));
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    Fmi2Instance *w;
    void *(*calloc_fn)(size_t, size_t) = calloc;
    void (*free_fn)(void *) = free;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions) return NULL;
    if (functions->allocateMemory && functions->freeMemory) {
        calloc_fn = functions->allocateMemory;
        free_fn = functions->freeMemory;
    }
    w = (Fmi2Instance *)calloc_fn(1, sizeof *w);
    if (!w) return NULL;
    w->cb = *functions;
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        fmi2_log(w, instanceName ? instanceName : "", RT_ERROR, "logStatusError",
                 "fmi2Instantiate: unknown fmuType");
        free_fn(w);
        return NULL;
    }
    w->rt = rt_instantiate(__func__, RT_FMI2,
                           fmuType == fmi2ModelExchange ? RT_MODEL_EXCHANGE : RT_CO_SIMULATION,
                           instanceName, fmuGUID, fmi2_log, w, loggingOn != fmi2False,
                           calloc_fn, free_fn);
    if (!w->rt) {
        free_fn(w);
        return NULL;
    }
    return w;
}

void fmi2FreeInstance(fmi2Component c)
{
    Fmi2Instance *w = (Fmi2Instance *)c;
    void (*free_fn)(void *);
    if (!w) return;
    free_fn = w->rt->free_fn;
    rt_free(w->rt);
    free_fn(w);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime)
{
    INSTANCE(c);
    return ST(rt_setup_experiment(I, __func__, toleranceDefined != fmi2False, tolerance,
                                  startTime, stopTimeDefined != fmi2False, stopTime));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    INSTANCE(c);
    return ST(rt_enter_initialization_mode(I, __func__));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    INSTANCE(c);
    return ST(rt_exit_initialization_mode(I, __func__));
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    INSTANCE(c);
    return ST(rt_terminate(I, __func__));
}

fmi2Status fmi2Reset(fmi2Component c)
{
    INSTANCE(c);
    return ST(rt_reset(I, __func__));
}

/* ---- variables ------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    INSTANCE(c);
    return ST(rt_get_real(I, __func__, VR(vr), nvr, value));
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    INSTANCE(c);
    return ST(rt_get_integer(I, __func__, VR(vr), nvr, (int32_t *)value));
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    INSTANCE(c);
    return ST(rt_get_boolean(I, __func__, VR(vr), nvr, NULL, value));
}

static fmi2Status no_strings(RtInstance *I, const char *fn, const fmi2ValueReference vr[],
                             size_t nvr)
{
    if (nvr == 0) return fmi2OK;
    if (!vr) return ST(rt_check_ptr(I, fn, vr, "vr"));
    rt_log(I, RT_ERROR, RT_LOG_STATUS_ERROR, "%s: the model has no String variables (vr %u)", fn,
           vr[0]);
    return fmi2Error;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    INSTANCE(c);
    (void)value;
    return no_strings(I, __func__, vr, nvr);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    INSTANCE(c);
    return ST(rt_set_real(I, __func__, VR(vr), nvr, value));
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    INSTANCE(c);
    return ST(rt_set_integer(I, __func__, VR(vr), nvr, (const int32_t *)value));
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    INSTANCE(c);
    return ST(rt_set_boolean(I, __func__, VR(vr), nvr, NULL, value));
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    INSTANCE(c);
    (void)value;
    return no_strings(I, __func__, vr, nvr);
}

/* ---- FMU state --------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    INSTANCE(c);
    return ST(rt_get_fmu_state(I, __func__, FMUstate));
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    INSTANCE(c);
    return ST(rt_set_fmu_state(I, __func__, FMUstate));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    INSTANCE(c);
    return ST(rt_free_fmu_state(I, __func__, FMUstate));
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    INSTANCE(c);
    return ST(rt_serialized_size(I, __func__, FMUstate, size));
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    INSTANCE(c);
    return ST(rt_serialize(I, __func__, FMUstate, (unsigned char *)serializedState, size));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    INSTANCE(c);
    return ST(rt_deserialize(I, __func__, (const unsigned char *)serializedState, size,
                             FMUstate));
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    INSTANCE(c);
    return ST(rt_directional_derivative(I, __func__, VR(vUnknown_ref), nUnknown,
                                        VR(vKnown_ref), nKnown, dvKnown, dvUnknown));
}

/* ---- Model Exchange -------------------------------------------------------- */

fmi2Status fmi2EnterEventMode(fmi2Component c)
{
    INSTANCE(c);
    return ST(rt_enter_event_mode(I, __func__));
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo)
{
    bool changed = false;
    RtStatus s;
    INSTANCE(c);
    if (rt_check_ptr(I, __func__, eventInfo, "fmi2eventInfo")) return fmi2Error;
    if (I->kind != RT_MODEL_EXCHANGE) return ST(rt_check_state(I, __func__, 0));
    s = rt_update_discrete_states(I, __func__, &changed);
    if (s != RT_OK) return ST(s);
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = changed ? fmi2True : fmi2False;
    eventInfo->nextEventTime = 0.0;
    eventInfo->nextEventTimeDefined =
        rt_next_event_time(I, &eventInfo->nextEventTime) ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    INSTANCE(c);
    return ST(rt_enter_continuous_time_mode(I, __func__));
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation)
{
    bool ev = false, term = false;
    RtStatus s;
    INSTANCE(c);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (rt_check_ptr(I, __func__, enterEventMode, "enterEventMode") ||
        rt_check_ptr(I, __func__, terminateSimulation, "terminateSimulation"))
        return fmi2Error;
    s = rt_completed_integrator_step(I, __func__, &ev, &term);
    if (s != RT_OK) return ST(s);
    *enterEventMode = ev ? fmi2True : fmi2False;
    *terminateSimulation = term ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    INSTANCE(c);
    return ST(rt_set_time(I, __func__, time));
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    INSTANCE(c);
    return ST(rt_set_continuous_states(I, __func__, x, nx));
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    INSTANCE(c);
    return ST(rt_get_derivatives(I, __func__, derivatives, nx));
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    INSTANCE(c);
    return ST(rt_get_event_indicators(I, __func__, eventIndicators, ni));
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    INSTANCE(c);
    return ST(rt_get_continuous_states(I, __func__, x, nx));
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    INSTANCE(c);
    return ST(rt_get_nominals(I, __func__, x_nominal, nx));
}

/* ---- Co-Simulation ----------------------------------------------------------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    INSTANCE(c);
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return ST(rt_unsupported(I, __func__, "canInterpolateInputs is false"));
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[])
{
    INSTANCE(c);
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return ST(rt_unsupported(I, __func__, "maxOutputDerivativeOrder is 0"));
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    INSTANCE(c);
    (void)noSetFMUStatePriorToCurrentPoint;
    return ST(rt_do_step(I, __func__, currentCommunicationPoint, communicationStepSize));
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    INSTANCE(c);
    /* DoStep is synchronous: there is never a step in progress to cancel */
    return ST(rt_check_state(I, __func__, 0));
}

static const unsigned S_STATUS = RT_S_STEP | RT_S_TERM | RT_S_ERR;

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    INSTANCE(c);
    if (rt_check_state(I, __func__, S_STATUS) || rt_check_ptr(I, __func__, value, "value"))
        return fmi2Error;
    if (s != fmi2DoStepStatus)
        return ST(rt_unsupported(I, __func__, "only fmi2DoStepStatus is an fmi2Status"));
    *value = I->state == RT_ERROR_STATE ? fmi2Error : fmi2OK;
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    INSTANCE(c);
    if (rt_check_state(I, __func__, S_STATUS) || rt_check_ptr(I, __func__, value, "value"))
        return fmi2Error;
    if (s != fmi2LastSuccessfulTime)
        return ST(rt_unsupported(I, __func__, "only fmi2LastSuccessfulTime is a Real status"));
    *value = I->last_successful_time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    INSTANCE(c);
    (void)s;
    (void)value;
    return ST(rt_unsupported(I, __func__, "there is no Integer status"));
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    INSTANCE(c);
    if (rt_check_state(I, __func__, S_STATUS) || rt_check_ptr(I, __func__, value, "value"))
        return fmi2Error;
    if (s != fmi2Terminated)
        return ST(rt_unsupported(I, __func__, "only fmi2Terminated is a Boolean status"));
    *value = fmi2False; /* the FMU never requests termination */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    INSTANCE(c);
    (void)s;
    (void)value;
    return ST(rt_unsupported(I, __func__, "DoStep is never pending"));
}
