/*
 * fmi3_adapter.c - FMI 3.0 FMUs behind the master's FMI 2.0-typed call table (fmi_api.h).
 *
 * Each adapter takes the fmi2Component the master holds, which is an Fmi3Wrap: the FMI 3.0
 * instance, the FMU library's fmi3* functions and what FMI 2.0 passes in separate calls
 * (fmi2SetupExperiment's tolerance and times go to fmi3EnterInitializationMode).  The value
 * types the master exchanges map as Real = Float64, Integer = Int32 (the same C type here),
 * Boolean = fmi3Boolean (bool, converted element by element); Float64 arrays are read and
 * written whole (get_real_array / set_real_array: fmi3Get/SetFloat64 with nValues); other
 * FMI 3.0 types are rejected by the system loader before a run.  Status codes are the same
 * numbers in both versions (OK .. Fatal).  Co-Simulation runs without event mode and without
 * early return, which is the FMI 2.0 behaviour the master expects.  An FMU that asks to
 * terminate in fmi3DoStep (terminateSimulation = true) is reported the FMI 2.0 way: the
 * adapter returns fmi2Discard, and the status queries answer fmi2Terminated = true and
 * fmi2LastSuccessfulTime = the fmi3DoStep's lastSuccessfulTime.  fmi3_adapter_call_name
 * gives the FMI 3.0 name of every call, so the master's messages name fmi3DoStep, not
 * fmi2DoStep.
 */
#define _POSIX_C_SOURCE 200809L

#include <dlfcn.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"
#include "fmi_api.h"

typedef struct {
    fmi3InstantiateModelExchangeTYPE *instantiate_me;
    fmi3InstantiateCoSimulationTYPE *instantiate_cs;
    fmi3FreeInstanceTYPE *free_instance;
    fmi3EnterInitializationModeTYPE *enter_init;
    fmi3ExitInitializationModeTYPE *exit_init;
    fmi3TerminateTYPE *terminate;
    fmi3GetFloat64TYPE *get_float64;
    fmi3GetInt32TYPE *get_int32;
    fmi3GetBooleanTYPE *get_boolean;
    fmi3SetFloat64TYPE *set_float64;
    fmi3SetInt32TYPE *set_int32;
    fmi3SetBooleanTYPE *set_boolean;
    fmi3SetTimeTYPE *set_time;
    fmi3SetContinuousStatesTYPE *set_states;
    fmi3GetContinuousStatesTYPE *get_states;
    fmi3GetNominalsOfContinuousStatesTYPE *get_nominals;
    fmi3GetContinuousStateDerivativesTYPE *get_derivatives;
    fmi3GetEventIndicatorsTYPE *get_event_indicators;
    fmi3EnterEventModeTYPE *enter_event_mode;
    fmi3UpdateDiscreteStatesTYPE *update_discrete_states;
    fmi3EnterContinuousTimeModeTYPE *enter_continuous_time_mode;
    fmi3CompletedIntegratorStepTYPE *completed_integrator_step;
    fmi3DoStepTYPE *do_step;
} Fmi3Fns;

typedef struct {
    fmi3Instance inst;
    const Fmi3Fns *fns;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    char name[128];
    fmi3Boolean tolerance_defined, stop_defined;
    fmi3Float64 tolerance, start, stop;
    int terminated;               /* the last fmi3DoStep asked to terminate */
    fmi3Float64 last_time;        /* ... and its lastSuccessfulTime */
} Fmi3Wrap;

#define W(c) ((Fmi3Wrap *)(c))
#define CHUNK 64   /* Boolean conversion buffer (the master sends at most 32 at once) */

static void log_bridge(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                       fmi3String message)
{
    const Fmi3Wrap *w = (const Fmi3Wrap *)env;
    if (w && w->logger)
        w->logger(w->env, w->name, (fmi2Status)status, category ? category : "",
                  "%s", message ? message : "");
}

fmi2Component fmi3_adapter_instantiate(void *fns, const char *name, int me, const char *token,
                                       const char *resource_path, fmi2CallbackLogger logger,
                                       fmi2ComponentEnvironment env)
{
    const Fmi3Fns *f = (const Fmi3Fns *)fns;
    Fmi3Wrap *w = (Fmi3Wrap *)calloc(1, sizeof *w);
    if (!w) return NULL;
    w->fns = f;
    w->logger = logger;
    w->env = env;
    snprintf(w->name, sizeof w->name, "%s", name);
    w->inst = me ? f->instantiate_me(name, token, resource_path, fmi3False, fmi3False, w,
                                     log_bridge)
                 : f->instantiate_cs(name, token, resource_path, fmi3False, fmi3False,
                                     fmi3False, fmi3False, NULL, 0, w, log_bridge, NULL);
    if (!w->inst) {
        free(w);
        return NULL;
    }
    return w;
}

static void a_free_instance(fmi2Component c)
{
    if (!c) return;
    W(c)->fns->free_instance(W(c)->inst);
    free(c);
}

static fmi2Status a_setup_experiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol,
                                     fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop)
{
    W(c)->tolerance_defined = tol_defined != fmi2False;
    W(c)->tolerance = tol;
    W(c)->start = start;
    W(c)->stop_defined = stop_defined != fmi2False;
    W(c)->stop = stop;
    return fmi2OK;
}

static fmi2Status a_enter_init(fmi2Component c)
{
    const Fmi3Wrap *w = W(c);
    return (fmi2Status)w->fns->enter_init(w->inst, w->tolerance_defined, w->tolerance, w->start,
                                          w->stop_defined, w->stop);
}

static fmi2Status a_exit_init(fmi2Component c)
{
    return (fmi2Status)W(c)->fns->exit_init(W(c)->inst);
}

static fmi2Status a_terminate(fmi2Component c)
{
    return (fmi2Status)W(c)->fns->terminate(W(c)->inst);
}

static fmi2Status a_get_real(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                             fmi2Real v[])
{
    return (fmi2Status)W(c)->fns->get_float64(W(c)->inst, vr, n, v, n);
}

static fmi2Status a_get_integer(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                fmi2Integer v[])
{
    return (fmi2Status)W(c)->fns->get_int32(W(c)->inst, vr, n, (fmi3Int32 *)v, n);
}

static fmi2Status a_get_boolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                fmi2Boolean v[])
{
    fmi3Boolean b[CHUNK];
    size_t done = 0;
    while (done < n) {
        const size_t k = n - done < CHUNK ? n - done : CHUNK;
        size_t i;
        const fmi3Status st = W(c)->fns->get_boolean(W(c)->inst, vr + done, k, b, k);
        if (st > fmi3Warning) return (fmi2Status)st;
        for (i = 0; i < k; ++i) v[done + i] = b[i] ? fmi2True : fmi2False;
        done += k;
    }
    return fmi2OK;
}

static fmi2Status a_set_real(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                             const fmi2Real v[])
{
    return (fmi2Status)W(c)->fns->set_float64(W(c)->inst, vr, n, v, n);
}

static fmi2Status a_set_integer(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                const fmi2Integer v[])
{
    return (fmi2Status)W(c)->fns->set_int32(W(c)->inst, vr, n, (const fmi3Int32 *)v, n);
}

static fmi2Status a_set_boolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                const fmi2Boolean v[])
{
    fmi3Boolean b[CHUNK];
    size_t done = 0;
    while (done < n) {
        const size_t k = n - done < CHUNK ? n - done : CHUNK;
        size_t i;
        fmi3Status st;
        for (i = 0; i < k; ++i) b[i] = v[done + i] != fmi2False;
        st = W(c)->fns->set_boolean(W(c)->inst, vr + done, k, b, k);
        if (st > fmi3Warning) return (fmi2Status)st;
        done += k;
    }
    return fmi2OK;
}

static fmi2Status a_set_time(fmi2Component c, fmi2Real t)
{
    return (fmi2Status)W(c)->fns->set_time(W(c)->inst, t);
}

static fmi2Status a_set_states(fmi2Component c, const fmi2Real x[], size_t n)
{
    return (fmi2Status)W(c)->fns->set_states(W(c)->inst, x, n);
}

static fmi2Status a_get_states(fmi2Component c, fmi2Real x[], size_t n)
{
    return (fmi2Status)W(c)->fns->get_states(W(c)->inst, x, n);
}

static fmi2Status a_get_nominals(fmi2Component c, fmi2Real x[], size_t n)
{
    return (fmi2Status)W(c)->fns->get_nominals(W(c)->inst, x, n);
}

static fmi2Status a_get_derivatives(fmi2Component c, fmi2Real dx[], size_t n)
{
    return (fmi2Status)W(c)->fns->get_derivatives(W(c)->inst, dx, n);
}

static fmi2Status a_get_event_indicators(fmi2Component c, fmi2Real z[], size_t n)
{
    return (fmi2Status)W(c)->fns->get_event_indicators(W(c)->inst, z, n);
}

static fmi2Status a_enter_event_mode(fmi2Component c)
{
    return (fmi2Status)W(c)->fns->enter_event_mode(W(c)->inst);
}

static fmi2Status a_new_discrete_states(fmi2Component c, fmi2EventInfo *info)
{
    fmi3Boolean again = fmi3False, term = fmi3False, nominals = fmi3False, values = fmi3False,
                next_defined = fmi3False;
    fmi3Float64 next = 0.0;
    const fmi3Status st = W(c)->fns->update_discrete_states(W(c)->inst, &again, &term,
                                                            &nominals, &values, &next_defined,
                                                            &next);
    info->newDiscreteStatesNeeded = again ? fmi2True : fmi2False;
    info->terminateSimulation = term ? fmi2True : fmi2False;
    info->nominalsOfContinuousStatesChanged = nominals ? fmi2True : fmi2False;
    info->valuesOfContinuousStatesChanged = values ? fmi2True : fmi2False;
    info->nextEventTimeDefined = next_defined ? fmi2True : fmi2False;
    info->nextEventTime = next;
    return (fmi2Status)st;
}

static fmi2Status a_enter_continuous_time_mode(fmi2Component c)
{
    return (fmi2Status)W(c)->fns->enter_continuous_time_mode(W(c)->inst);
}

static fmi2Status a_completed_integrator_step(fmi2Component c, fmi2Boolean no_set_prior,
                                              fmi2Boolean *enter, fmi2Boolean *term)
{
    fmi3Boolean e = fmi3False, tm = fmi3False;
    const fmi3Status st = W(c)->fns->completed_integrator_step(W(c)->inst,
                                                               no_set_prior != fmi2False, &e,
                                                               &tm);
    *enter = e ? fmi2True : fmi2False;
    *term = tm ? fmi2True : fmi2False;
    return (fmi2Status)st;
}

static fmi2Status a_do_step(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior)
{
    Fmi3Wrap *w = W(c);
    fmi3Boolean event = fmi3False, term = fmi3False, early = fmi3False;
    fmi3Float64 last = t + h;
    const fmi3Status st = w->fns->do_step(w->inst, t, h, no_set_prior != fmi2False, &event,
                                          &term, &early, &last);
    w->terminated = 0;
    w->last_time = last;
    if (st == fmi3Discard) {           /* the step did not complete: up to lastSuccessfulTime */
        w->terminated = term != fmi3False;
        return fmi2Discard;
    }
    if (st > fmi3Warning) return (fmi2Status)st;
    if (term) {                        /* FMI 2.0's way: Discard, then fmi2Terminated */
        w->terminated = 1;
        return fmi2Discard;
    }
    if (early) {
        log_bridge(w, fmi3Error, "logStatusError",
                   "fmi3DoStep returned early (earlyReturn = true) although the master "
                   "instantiated it with earlyReturnAllowed = false");
        return fmi2Error;
    }
    return (fmi2Status)st;
}

static fmi2Status a_get_boolean_status(fmi2Component c, const fmi2StatusKind kind,
                                       fmi2Boolean *value)
{
    if (kind != fmi2Terminated) return fmi2Discard;
    *value = W(c)->terminated ? fmi2True : fmi2False;
    return fmi2OK;
}

static fmi2Status a_get_real_status(fmi2Component c, const fmi2StatusKind kind,
                                    fmi2Real *value)
{
    if (kind != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = W(c)->last_time;
    return fmi2OK;
}

static fmi2Status a_get_real_array(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                   fmi2Real values[], size_t nvalues)
{
    return (fmi2Status)W(c)->fns->get_float64(W(c)->inst, vr, nvr, values, nvalues);
}

static fmi2Status a_set_real_array(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                   const fmi2Real values[], size_t nvalues)
{
    return (fmi2Status)W(c)->fns->set_float64(W(c)->inst, vr, nvr, values, nvalues);
}

const char *fmi3_adapter_call_name(ExoFmiCall call, int me)
{
    switch (call) {
    case EXO_CALL_INSTANTIATE:
        return me ? "fmi3InstantiateModelExchange" : "fmi3InstantiateCoSimulation";
    case EXO_CALL_FREE_INSTANCE: return "fmi3FreeInstance";
    case EXO_CALL_SETUP_EXPERIMENT:          /* its arguments go to the next call */
    case EXO_CALL_ENTER_INIT: return "fmi3EnterInitializationMode";
    case EXO_CALL_EXIT_INIT: return "fmi3ExitInitializationMode";
    case EXO_CALL_TERMINATE: return "fmi3Terminate";
    case EXO_CALL_GET_REAL: return "fmi3GetFloat64";
    case EXO_CALL_GET_INTEGER: return "fmi3GetInt32";
    case EXO_CALL_GET_BOOLEAN: return "fmi3GetBoolean";
    case EXO_CALL_SET_REAL: return "fmi3SetFloat64";
    case EXO_CALL_SET_INTEGER: return "fmi3SetInt32";
    case EXO_CALL_SET_BOOLEAN: return "fmi3SetBoolean";
    case EXO_CALL_SET_TIME: return "fmi3SetTime";
    case EXO_CALL_SET_STATES: return "fmi3SetContinuousStates";
    case EXO_CALL_GET_STATES: return "fmi3GetContinuousStates";
    case EXO_CALL_GET_NOMINALS: return "fmi3GetNominalsOfContinuousStates";
    case EXO_CALL_GET_DERIVATIVES: return "fmi3GetContinuousStateDerivatives";
    case EXO_CALL_GET_EVENT_INDICATORS: return "fmi3GetEventIndicators";
    case EXO_CALL_ENTER_EVENT_MODE: return "fmi3EnterEventMode";
    case EXO_CALL_NEW_DISCRETE_STATES: return "fmi3UpdateDiscreteStates";
    case EXO_CALL_ENTER_CONTINUOUS_TIME_MODE: return "fmi3EnterContinuousTimeMode";
    case EXO_CALL_COMPLETED_INTEGRATOR_STEP: return "fmi3CompletedIntegratorStep";
    case EXO_CALL_DO_STEP:
    case EXO_CALL_GET_BOOLEAN_STATUS:        /* fmi3DoStep's terminateSimulation */
    case EXO_CALL_GET_REAL_STATUS:           /* fmi3DoStep's lastSuccessfulTime */
        return "fmi3DoStep";
    case EXO_CALL_COUNT: break;
    }
    return "an FMI 3.0 function";
}

void fmi3_adapter_unload(void *fns)
{
    free(fns);
}

void *fmi3_adapter_load(void *lib, int me, Fmi2Api *api, char *err, size_t err_len)
{
    Fmi3Fns *f = (Fmi3Fns *)calloc(1, sizeof *f);
    const char *missing = NULL;
    if (!f) {
        snprintf(err, err_len, "out of memory");
        return NULL;
    }
#define LOAD3(field, name)                                              \
    do {                                                                \
        *(void **)(&f->field) = dlsym(lib, name);                       \
        if (!f->field && !missing) missing = name;                      \
    } while (0)
    if (me) {
        LOAD3(instantiate_me, "fmi3InstantiateModelExchange");
    } else {
        LOAD3(instantiate_cs, "fmi3InstantiateCoSimulation");
    }
    LOAD3(free_instance, "fmi3FreeInstance");
    LOAD3(enter_init, "fmi3EnterInitializationMode");
    LOAD3(exit_init, "fmi3ExitInitializationMode");
    LOAD3(terminate, "fmi3Terminate");
    LOAD3(get_float64, "fmi3GetFloat64");
    LOAD3(get_int32, "fmi3GetInt32");
    LOAD3(get_boolean, "fmi3GetBoolean");
    LOAD3(set_float64, "fmi3SetFloat64");
    LOAD3(set_int32, "fmi3SetInt32");
    LOAD3(set_boolean, "fmi3SetBoolean");
    if (me) {
        LOAD3(set_time, "fmi3SetTime");
        LOAD3(set_states, "fmi3SetContinuousStates");
        LOAD3(get_states, "fmi3GetContinuousStates");
        LOAD3(get_nominals, "fmi3GetNominalsOfContinuousStates");
        LOAD3(get_derivatives, "fmi3GetContinuousStateDerivatives");
        LOAD3(get_event_indicators, "fmi3GetEventIndicators");
        LOAD3(enter_event_mode, "fmi3EnterEventMode");
        LOAD3(update_discrete_states, "fmi3UpdateDiscreteStates");
        LOAD3(enter_continuous_time_mode, "fmi3EnterContinuousTimeMode");
        LOAD3(completed_integrator_step, "fmi3CompletedIntegratorStep");
    } else {
        LOAD3(do_step, "fmi3DoStep");
    }
#undef LOAD3
    if (missing) {
        snprintf(err, err_len, "has no function %s", missing);
        free(f);
        return NULL;
    }
    memset(api, 0, sizeof *api);   /* instantiate stays NULL: fmi3_adapter_instantiate */
    api->free_instance = a_free_instance;
    api->setup_experiment = a_setup_experiment;
    api->enter_init = a_enter_init;
    api->exit_init = a_exit_init;
    api->terminate = a_terminate;
    api->get_real = a_get_real;
    api->get_integer = a_get_integer;
    api->get_boolean = a_get_boolean;
    api->set_real = a_set_real;
    api->set_integer = a_set_integer;
    api->set_boolean = a_set_boolean;
    if (me) {
        api->set_time = a_set_time;
        api->set_states = a_set_states;
        api->get_states = a_get_states;
        api->get_nominals = a_get_nominals;
        api->get_derivatives = a_get_derivatives;
        api->get_event_indicators = a_get_event_indicators;
        api->enter_event_mode = a_enter_event_mode;
        api->new_discrete_states = a_new_discrete_states;
        api->enter_continuous_time_mode = a_enter_continuous_time_mode;
        api->completed_integrator_step = a_completed_integrator_step;
    } else {
        api->do_step = a_do_step;
        api->get_boolean_status = a_get_boolean_status;
        api->get_real_status = a_get_real_status;
    }
    api->get_real_array = a_get_real_array;
    api->set_real_array = a_set_real_array;
    return f;
}
