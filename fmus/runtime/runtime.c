/*
 * runtime.c - the FMI-independent core of the FMU runtime.
 *
 * WHAT IS IMPLEMENTED
 *   One C99 implementation of FMI 2.0 and FMI 3.0, Model Exchange and
 *   Co-Simulation, on top of model.h.  fmi2.c / fmi3.c translate the API calls
 *   into the rt_* functions below; exactly one of them is linked into a
 *   binary together with this file, integrator.c, the generated model_vars.c
 *   and the model sources.  There are no globals except const tables: every
 *   FMU instance owns its ModelData, integrator workspace and scratch
 *   buffers, so any number of instances run side by side.
 *
 *   - Lifecycle: instantiate (instantiation token / GUID checked against the
 *     generated model_info), setup experiment, enter/exit initialization
 *     mode, terminate, reset (back to the start values of the variable
 *     table), free.
 *   - Variables: get/set of Real (Float64), Integer (Int32) and Boolean by
 *     value reference, vr 0 being the independent variable time (read-only).
 *     Every set is checked before anything is stored: unknown value
 *     reference, wrong type, NaN or infinite value, value outside the
 *     declared min/max, causality/variability that forbids setting in the
 *     current state (see SET RULES).  A rejected set stores nothing, returns
 *     an error and leaves the instance usable (no transition to an error
 *     state).  A set of several values is atomic.
 *   - model_validate() is called when initialization mode is left and after
 *     every change of a tunable parameter after initialization; on failure
 *     the call returns an error with the model's message (and a rejected
 *     tunable change is rolled back).
 *   - Lazy evaluation: any set, SetTime, SetContinuousStates or event update
 *     marks the instance dirty; model_evaluate() runs when derivatives,
 *     outputs, event indicators or other values are requested afterwards.  In
 *     initialization mode model_initialize() runs before model_evaluate(), so
 *     calculated parameters are available there too.  Calculated parameters
 *     are computed by model_initialize() only (a tunable parameter change
 *     does not rerun it: models compute tunable-dependent quantities in
 *     model_evaluate()).
 *   - Model Exchange: SetTime, Set/GetContinuousStates, GetDerivatives,
 *     GetEventIndicators (the event-indicator variables of the manifest),
 *     GetNominalsOfContinuousStates (all 1.0), CompletedIntegratorStep (never
 *     requests an event), EnterEventMode, NewDiscreteStates /
 *     UpdateDiscreteStates (model_event_update(); valuesOfContinuousStates-
 *     Changed reports its result; time events only for sampled models, see
 *     below), EnterContinuousTimeMode.
 *     Discrete inputs set in event mode are seen by that event update.
 *   - Co-Simulation: DoStep integrates with the embedded Dormand-Prince 5(4)
 *     (see THE INTEGRATOR), inputs held constant over the step, with
 *     state-event location inside the step.  A change of a discrete input or
 *     a tunable parameter between steps is handled as an event (one
 *     model_event_update()) at the start of the next DoStep.  After
 *     initialization mode is left, one model_event_update() is made at the
 *     start time (as a Model Exchange importer would do).  FMI 3.0
 *     Co-Simulation with eventModeUsed: Event Mode is entered after
 *     initialization and on request; the FMU itself never asks for event
 *     handling (eventHandlingNeeded = false, earlyReturn = false).
 *   - Sampled (discrete-time) models (manifest [model] sample_period; a
 *     controller): model_sample() runs at every instant t_k = t0 + k Ts, t0
 *     the time when initialization mode was left, Ts the value of the fixed
 *     parameter the manifest names.  Co-Simulation: DoStep(t, h) accepts only
 *     h = n Ts, n >= 1 an integer (relative tolerance 1e-9 plus the rounding
 *     of t; other steps are an error naming Ts and h; h = 0 is accepted and
 *     runs no sample), and only t = t_k, the next sample instant, within a
 *     tolerance that grows with k as the rounding of an importer's t += h
 *     does (sample_tol, at most Ts / 4; other t are an error naming t_k).
 *     It runs the samples at t_k, t_k + Ts, ..., t_k + (n - 1) Ts (the FMU's
 *     own grid) with the inputs set before
 *     the call; the outputs after DoStep are those of the last sample (held
 *     until the next one), so a master that sets the inputs at t and calls
 *     DoStep(t, Ts) gets the outputs the firmware writes at t.  A model with
 *     continuous states too is integrated between the samples.  Model
 *     Exchange: every event update (NewDiscreteStates/UpdateDiscreteStates)
 *     at a time t >= t_k (same tolerance) runs the sample (once) before
 *     model_event_update(),
 *     and t_(k+1) is announced as nextEventTime (also after the initial event
 *     update at t0, which runs the sample k = 0).
 *   - Model memory: ModelData.opaque, model_info.opaque_size bytes per
 *     instance (manifest [model] memory), zeroed at instantiate and reset,
 *     initialised by the model in model_initialize().
 *   - FMU state: get/set/free, serialize/deserialize.  A state holds time,
 *     the r/i/b arrays, the model memory, the index of the next sample, the
 *     state-machine state, the dirty flags, the
 *     integrator's proposed next step size, the last successful time and the
 *     reference signs of the event indicators: restoring it continues
 *     bit-identically.  The serialized form starts with a header (magic
 *     "EXOFMUST", format version, a hash of the instantiation token, array
 *     sizes, total size, a 64-bit FNV-1a checksum of the body) that is checked
 *     on deserialization; the decoded state is then validated
 *     (validate_fmu_state: parameters and inputs against min/max, finiteness,
 *     model_validate and the model memory hook) before it replaces anything.
 *   - Work limits: DoStep refuses more than 1e7 samples or 1e7 internal
 *     steps of cs_max_step up front, an integration stops after 1e7 internal
 *     steps, an ME event update refuses a jump of more than 1e7 samples.
 *   - Directional derivatives (and FMI 3.0 adjoint derivatives): unknowns are
 *     outputs or state derivatives, knowns are states, inputs or parameters
 *     (Real).  They are computed inside the FMU by central differences along
 *     the seed direction: with h_j = cbrt(DBL_EPSILON) * max(1, |x_j|) the
 *     scalar step is eps = min over nonzero seeds of h_j / |seed_j| (no known
 *     is perturbed by more than its h_j), and J*seed = (f(x + eps*seed) -
 *     f(x - eps*seed)) / (2*eps).  Calculated parameters are not recomputed
 *     for the perturbed points.  All variable values are restored exactly
 *     afterwards.  The adjoint J^T*seed is obtained from one directional
 *     derivative per known.
 *   - Logging: error messages always reach the logger; all other messages
 *     obey the categories logEvents, logStatusWarning, logStatusError and
 *     logAll (loggingOn at instantiation switches all of them; SetDebugLogging
 *     with no categories switches all, otherwise the listed ones).  Every
 *     message starts with the name of the FMI function.
 *   - Misuse never crashes: a NULL instance returns an error, NULL array
 *     arguments with a non-zero length return an error, size mismatches
 *     return an error.
 *
 * THE STATE MACHINE (RtState; names in messages follow the FMI version)
 *   Instantiated --EnterInitializationMode--> InitializationMode
 *   InitializationMode --ExitInitializationMode--> EventMode (ME, and FMI 3.0
 *       CS with eventModeUsed) or StepComplete / StepMode (CS)
 *   EventMode --EnterContinuousTimeMode (ME)--> ContinuousTimeMode
 *   EventMode --EnterStepMode (FMI 3.0 CS)--> StepMode
 *   ContinuousTimeMode --EnterEventMode--> EventMode;
 *   StepMode --EnterEventMode (FMI 3.0 CS with eventModeUsed)--> EventMode
 *   StepComplete/StepMode --DoStep--> same state (or Error when the
 *       integration fails)
 *   EventMode, ContinuousTimeMode, StepComplete/StepMode --Terminate--> Terminated
 *   any --Reset--> Instantiated (start values); any --FreeInstance--> gone.
 *   A call in a state where the standard does not allow it returns an error
 *   naming the function and the state and changes nothing.
 *
 * SET RULES (after the state check of the function itself)
 *   time, constants, calculated parameters: never.  Fixed parameters: before
 *   initialization mode is left.  Tunable parameters: also in event mode (ME)
 *   or step/event mode (CS).  Continuous inputs: also in event and
 *   continuous-time mode (ME) or step/event mode (CS).  Discrete inputs: also
 *   in event mode (ME) or step/event mode (CS).  States (their start values):
 *   before initialization mode is left; afterwards only through
 *   SetContinuousStates (ME).  Other outputs and locals: never.
 *   SetContinuousStates checks for NaN/infinity but not min/max (an
 *   integrator may overshoot a bound in a trial step).
 *
 * THE INTEGRATOR (Co-Simulation; integrator.c)
 *   Dormand-Prince 5(4), 5th-order solution propagated, FSAL, adaptive step
 *   size: a step is accepted when the RMS over the states of
 *   err_i / (atol nom_i + rtol * max(|x_i(t)|, |x_i(t+h)|)) is <= 1, where
 *   err_i is the embedded 4th/5th-order difference, rtol = cs_rtol, atol =
 *   cs_atol (both parameters of every FMU, see codegen/MANIFEST.md) and nom_i
 *   the state's nominal (manifest `nominal`, 1 by default; what
 *   GetNominalsOfContinuousStates returns, so an ME master scaling its
 *   absolute tolerances the usual way integrates alike); so rtol/atol
 *   bound the local error per step, not the global error.  The internal step
 *   never exceeds cs_max_step nor the end of the communication step; the
 *   proposed step size is carried over from one DoStep to the next.  The
 *   SetupExperiment / EnterInitializationMode tolerance is not used (cs_rtol
 *   is the one tolerance).
 *   Event location: after each accepted step the event indicators are
 *   compared with their reference signs (the signs at the start of the step).
 *   On a sign change (to the other sign or to exactly zero) the first
 *   crossing is located in the step with the 4th-order dense output of the
 *   step and the Illinois variant of regula falsi (earliest secant estimate
 *   over the indicators that changed sign, bisection when the bracket does
 *   not shrink fast enough) until the bracket is shorter than
 *   1e-12 * max(1, |t|).  The solution is advanced to the right end of the
 *   bracket (just after the crossing), model_event_update() is called, the
 *   model re-evaluated and the integration restarted from there to t + h.
 *   The indicators that triggered get an undetermined reference sign until
 *   the next accepted step (so a state resting on the surface after an event
 *   is not an immediate second event).  More than 10000 events in one DoStep
 *   is an error (Zeno behaviour).
 */
#include "runtime.h"

#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MI (&model_info)

static const char *const CATEGORY_NAMES[RT_N_LOG_CATEGORIES] = {
    "logEvents", "logStatusWarning", "logStatusError", "logAll"};

static const char *const STATE_NAMES_FMI2[RT_N_STATES] = {
    "Instantiated", "InitializationMode", "EventMode", "ContinuousTimeMode",
    "StepComplete", "Terminated", "Error"};
static const char *const STATE_NAMES_FMI3[RT_N_STATES] = {
    "Instantiated", "InitializationMode", "EventMode", "ContinuousTimeMode",
    "StepMode", "Terminated", "Error"};

static const unsigned S_EVALUATE = RT_S_INIT | RT_S_EVENT | RT_S_CONT | RT_S_STEP | RT_S_TERM;

/* ------------------------------------------------------------------------ */
/* logging                                                                   */

static void vlog_raw(RtLogFn log, void *env, const char *name, RtStatus status,
                     const char *category, const char *fmt, va_list ap)
{
    char buf[2048];
    if (!log) return;
    vsnprintf(buf, sizeof buf, fmt, ap);
    log(env, name ? name : "", status, category, buf);
}

static void log_raw(RtLogFn log, void *env, const char *name, RtStatus status,
                    const char *category, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 6, 7)))
#endif
    ;
static void log_raw(RtLogFn log, void *env, const char *name, RtStatus status,
                    const char *category, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vlog_raw(log, env, name, status, category, fmt, ap);
    va_end(ap);
}

void rt_log(const RtInstance *I, RtStatus status, RtLogCategory cat, const char *fmt, ...)
{
    va_list ap;
    if (!I || !I->log) return;
    if (status >= RT_ERROR) {
        cat = RT_LOG_STATUS_ERROR; /* errors always reach the logger */
    } else {
        if (status == RT_WARNING || status == RT_DISCARD) cat = RT_LOG_STATUS_WARNING;
        if (!I->category_on[cat] && !I->category_on[RT_LOG_ALL]) return;
    }
    va_start(ap, fmt);
    vlog_raw(I->log, I->log_env, I->name, status, CATEGORY_NAMES[cat], fmt, ap);
    va_end(ap);
}

const char *rt_state_name(const RtInstance *I)
{
    const char *const *names = I->version == RT_FMI3 ? STATE_NAMES_FMI3 : STATE_NAMES_FMI2;
    return (unsigned)I->state < RT_N_STATES ? names[I->state] : "?";
}

RtStatus rt_check_state(RtInstance *I, const char *fn, unsigned mask)
{
    if (mask & RT_S(I->state)) return RT_OK;
    rt_log(I, RT_ERROR, RT_LOG_STATUS_ERROR, "%s: not allowed in state %s", fn, rt_state_name(I));
    return RT_ERROR;
}

RtStatus rt_check_ptr(const RtInstance *I, const char *fn, const void *p, const char *what)
{
    if (p) return RT_OK;
    rt_log(I, RT_ERROR, RT_LOG_STATUS_ERROR, "%s: argument %s is NULL", fn, what);
    return RT_ERROR;
}

RtStatus rt_unsupported(RtInstance *I, const char *fn, const char *why)
{
    rt_log(I, RT_ERROR, RT_LOG_STATUS_ERROR, "%s: not supported (%s)", fn, why);
    return RT_ERROR;
}

static RtStatus fail(const RtInstance *I, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 2, 3)))
#endif
    ;
static RtStatus fail(const RtInstance *I, const char *fmt, ...)
{
    va_list ap;
    if (!I->log) return RT_ERROR;
    va_start(ap, fmt);
    vlog_raw(I->log, I->log_env, I->name, RT_ERROR, CATEGORY_NAMES[RT_LOG_STATUS_ERROR], fmt, ap);
    va_end(ap);
    return RT_ERROR;
}

/* ------------------------------------------------------------------------ */
/* variables                                                                 */

/* NULL for vr 0 (time) when it is not in the table, and for unknown vrs. */
static const ModelVariable *find_var(uint32_t vr)
{
    size_t lo = 0, hi = MI->n_variables;
    /* codegen numbers the variables densely from 1 (time, when listed, is 0): look at the
       direct positions first (O(1), no branch mispredictions of the search); any other
       sorted numbering still works through the binary search */
    if (vr >= 1 && vr - 1 < hi && MI->variables[vr - 1].vr == vr) return &MI->variables[vr - 1];
    if (vr < hi && MI->variables[vr].vr == vr) return &MI->variables[vr];
    while (lo < hi) {
        size_t mid = lo + (hi - lo) / 2;
        uint32_t v = MI->variables[mid].vr;
        if (v == vr) return &MI->variables[mid];
        if (v < vr) lo = mid + 1;
        else hi = mid;
    }
    return NULL;
}

static bool is_time(uint32_t vr, const ModelVariable *v)
{
    return v ? v->causality == MODEL_CAUSALITY_INDEPENDENT : vr == 0;
}

static const char *real_name(size_t index)
{
    size_t k;
    for (k = 0; k < MI->n_variables; k++)
        if (MI->variables[k].type == MODEL_REAL && MI->variables[k].index == index &&
            MI->variables[k].causality != MODEL_CAUSALITY_INDEPENDENT)
            return MI->variables[k].name;
    return "?";
}

static const char *type_name(ModelType t)
{
    return t == MODEL_REAL ? "Real" : t == MODEL_INTEGER ? "Integer" : "Boolean";
}

static void evaluate(RtInstance *I)
{
    if (I->state == RT_INITIALIZATION_MODE) model_initialize(&I->m);
    model_evaluate(&I->m);
    I->dirty = false;
}

static void ensure_evaluated(RtInstance *I)
{
    if (I->dirty && (RT_S(I->state) & S_EVALUATE)) evaluate(I);
}

/* Look up vr for a get/set of type t: RT_OK with *var (NULL for the
   independent variable time when it is not in the table) and *time, or an
   error (logged). */
static RtStatus lookup(RtInstance *I, const char *fn, uint32_t vr, ModelType t,
                       const ModelVariable **var, bool *time)
{
    const ModelVariable *v = find_var(vr);
    *var = v;
    *time = is_time(vr, v);
    if (*time) {
        if (t == MODEL_REAL) return RT_OK;
        return fail(I, "%s: vr %u is the independent variable time, a Real", fn, vr);
    }
    if (!v) return fail(I, "%s: unknown value reference %u", fn, vr);
    if (v->type != t)
        return fail(I, "%s: vr %u (%s) is a %s variable, not %s", fn, vr, v->name,
                    type_name(v->type), t == MODEL_INTEGER ? "an Integer" : t == MODEL_REAL ? "a Real" : "a Boolean");
    return RT_OK;
}

static RtStatus get_values(RtInstance *I, const char *fn, ModelType t, const uint32_t vr[],
                           size_t n, double *vd, int32_t *vi, bool *vb, int *vbi)
{
    size_t k;
    if (rt_check_state(I, fn, RT_S_ANY)) return RT_ERROR;
    if (n == 0) return RT_OK;
    if (rt_check_ptr(I, fn, vr, "vr")) return RT_ERROR;
    if (!vd && !vi && !vb && !vbi) return rt_check_ptr(I, fn, NULL, "value");
    ensure_evaluated(I);
    for (k = 0; k < n; k++) {
        bool time;
        const ModelVariable *v;
        if (lookup(I, fn, vr[k], t, &v, &time)) return RT_ERROR;
        switch (t) {
        case MODEL_REAL: vd[k] = time ? I->m.time : I->m.r[v->index]; break;
        case MODEL_INTEGER: vi[k] = I->m.i[v->index]; break;
        case MODEL_BOOLEAN:
            if (vb) vb[k] = I->m.b[v->index];
            else vbi[k] = I->m.b[v->index] ? 1 : 0;
            break;
        }
    }
    return RT_OK;
}

RtStatus rt_get_real(RtInstance *I, const char *fn, const uint32_t vr[], size_t n, double v[])
{
    return get_values(I, fn, MODEL_REAL, vr, n, v, NULL, NULL, NULL);
}

RtStatus rt_get_integer(RtInstance *I, const char *fn, const uint32_t vr[], size_t n,
                        int32_t v[])
{
    return get_values(I, fn, MODEL_INTEGER, vr, n, NULL, v, NULL, NULL);
}

RtStatus rt_get_boolean(RtInstance *I, const char *fn, const uint32_t vr[], size_t n, bool vb[],
                        int vi[])
{
    return get_values(I, fn, MODEL_BOOLEAN, vr, n, NULL, NULL, vb, vi);
}

/* NULL when v may be set in the current state, otherwise the reason. */
static const char *set_forbidden(const RtInstance *I, const ModelVariable *v)
{
    const bool pre = I->state == RT_INSTANTIATED || I->state == RT_INITIALIZATION_MODE;
    const bool me = I->kind == RT_MODEL_EXCHANGE;
    const RtState s = I->state;
    if (v->variability == MODEL_VARIABILITY_CONSTANT) return "a constant cannot be set";
    switch (v->causality) {
    case MODEL_CAUSALITY_INDEPENDENT: return "the independent variable cannot be set";
    case MODEL_CAUSALITY_CALCULATED_PARAMETER: return "a calculated parameter cannot be set";
    case MODEL_CAUSALITY_PARAMETER:
        if (pre) return NULL;
        if (v->variability != MODEL_VARIABILITY_TUNABLE)
            return "a fixed parameter can only be set before initialization mode is exited";
        if (me ? s == RT_EVENT_MODE : (s == RT_STEP || s == RT_EVENT_MODE)) return NULL;
        return me ? "a tunable parameter can only be set in event mode"
                  : "a tunable parameter can only be set between communication steps";
    case MODEL_CAUSALITY_INPUT:
        if (pre) return NULL;
        if (!me) return (s == RT_STEP || s == RT_EVENT_MODE) ? NULL : "not between steps";
        if (s == RT_EVENT_MODE) return NULL;
        if (v->variability == MODEL_VARIABILITY_CONTINUOUS && s == RT_CONTINUOUS_TIME_MODE)
            return NULL;
        return "a discrete input can only be set in event mode";
    case MODEL_CAUSALITY_OUTPUT:
    case MODEL_CAUSALITY_LOCAL:
        if (v->is_state && pre) return NULL;
        if (v->is_state) return "a continuous state can only be set by SetContinuousStates";
        return v->causality == MODEL_CAUSALITY_OUTPUT ? "an output cannot be set"
                                                      : "a local variable cannot be set";
    }
    return "not settable";
}

static void save_values(RtInstance *I)
{
    if (MI->n_real) memcpy(I->r_save, I->m.r, MI->n_real * sizeof(double));
    if (MI->n_integer) memcpy(I->i_save, I->m.i, MI->n_integer * sizeof(int32_t));
    if (MI->n_boolean) memcpy(I->b_save, I->m.b, MI->n_boolean * sizeof(bool));
}

static void restore_values(RtInstance *I)
{
    if (MI->n_real) memcpy(I->m.r, I->r_save, MI->n_real * sizeof(double));
    if (MI->n_integer) memcpy(I->m.i, I->i_save, MI->n_integer * sizeof(int32_t));
    if (MI->n_boolean) memcpy(I->m.b, I->b_save, MI->n_boolean * sizeof(bool));
}

static RtStatus set_values(RtInstance *I, const char *fn, ModelType t, const uint32_t vr[],
                           size_t n, const double *vd, const int32_t *vi, const bool *vb,
                           const int *vbi)
{
    size_t k;
    bool validate = false, discrete = false, changed = false;
    const bool post = I->state != RT_INSTANTIATED && I->state != RT_INITIALIZATION_MODE;
    if (rt_check_state(I, fn,
                       RT_S_INST | RT_S_INIT | RT_S_EVENT | RT_S_CONT | RT_S_STEP))
        return RT_ERROR;
    if (n == 0) return RT_OK;
    if (rt_check_ptr(I, fn, vr, "vr")) return RT_ERROR;
    if (!vd && !vi && !vb && !vbi) return rt_check_ptr(I, fn, NULL, "value");

    /* pass 1: check everything, store nothing */
    for (k = 0; k < n; k++) {
        bool time;
        const ModelVariable *v;
        const char *why;
        double x;
        if (lookup(I, fn, vr[k], t, &v, &time)) return RT_ERROR;
        if (time) return fail(I, "%s: vr %u is the independent variable time and cannot be set",
                              fn, vr[k]);
        why = set_forbidden(I, v);
        if (why)
            return fail(I, "%s: cannot set %s (vr %u) in state %s: %s", fn, v->name, vr[k],
                        rt_state_name(I), why);
        x = t == MODEL_REAL ? vd[k] : t == MODEL_INTEGER ? (double)vi[k]
                                                          : (vb ? (vb[k] ? 1.0 : 0.0)
                                                                : (vbi[k] ? 1.0 : 0.0));
        if (!isfinite(x))
            return fail(I, "%s: %s (vr %u) = %g is not a finite number", fn, v->name, vr[k], x);
        if (t != MODEL_BOOLEAN) {
            if (v->has_min && x < v->min)
                return fail(I, "%s: %s (vr %u) = %.17g is below its minimum %.17g", fn, v->name,
                            vr[k], x, v->min);
            if (v->has_max && x > v->max)
                return fail(I, "%s: %s (vr %u) = %.17g is above its maximum %.17g", fn, v->name,
                            vr[k], x, v->max);
        }
        if (post && v->causality == MODEL_CAUSALITY_PARAMETER) validate = discrete = true;
        if (post && v->causality == MODEL_CAUSALITY_INPUT &&
            v->variability != MODEL_VARIABILITY_CONTINUOUS)
            discrete = true;
    }

    /* pass 2: store, noting whether any value changed (bit for bit: -0.0 differs from 0.0) */
    if (validate) save_values(I);
    for (k = 0; k < n; k++) {
        const ModelVariable *v = find_var(vr[k]);
        switch (t) {
        case MODEL_REAL: {
            double *r = &I->m.r[v->index];
            changed = changed || memcmp(r, &vd[k], sizeof *r) != 0;
            *r = vd[k];
            break;
        }
        case MODEL_INTEGER:
            changed = changed || I->m.i[v->index] != vi[k];
            I->m.i[v->index] = vi[k];
            break;
        case MODEL_BOOLEAN: {
            const bool x = vb ? vb[k] : (vbi[k] != 0);
            changed = changed || I->m.b[v->index] != x;
            I->m.b[v->index] = x;
            break;
        }
        }
    }
    /* setting the values a variable already has changes nothing: the evaluated state stays
       valid (a master that writes every input at every step pays no re-evaluation) */
    if (!changed && post) return RT_OK;
    if (validate) {
        char msg[512] = "";
        if (model_validate(&I->m, msg, sizeof msg) != 0) {
            msg[sizeof msg - 1] = '\0';
            restore_values(I);
            return fail(I, "%s: invalid parameter value rejected: %s", fn, msg);
        }
    }
    I->dirty = true;
    if (discrete) I->discrete_changed = true;
    return RT_OK;
}

RtStatus rt_set_real(RtInstance *I, const char *fn, const uint32_t vr[], size_t n,
                     const double v[])
{
    return set_values(I, fn, MODEL_REAL, vr, n, v, NULL, NULL, NULL);
}

RtStatus rt_set_integer(RtInstance *I, const char *fn, const uint32_t vr[], size_t n,
                        const int32_t v[])
{
    return set_values(I, fn, MODEL_INTEGER, vr, n, NULL, v, NULL, NULL);
}

RtStatus rt_set_boolean(RtInstance *I, const char *fn, const uint32_t vr[], size_t n,
                        const bool vb[], const int vi[])
{
    return set_values(I, fn, MODEL_BOOLEAN, vr, n, NULL, NULL, vb, vi);
}

/* ------------------------------------------------------------------------ */
/* lifecycle                                                                 */

static void reset_values(RtInstance *I)
{
    size_t k;
    if (MI->n_real) memset(I->m.r, 0, MI->n_real * sizeof(double));
    if (MI->n_integer) memset(I->m.i, 0, MI->n_integer * sizeof(int32_t));
    if (MI->n_boolean) memset(I->m.b, 0, MI->n_boolean * sizeof(bool));
    for (k = 0; k < MI->n_variables; k++) {
        const ModelVariable *v = &MI->variables[k];
        if (v->causality == MODEL_CAUSALITY_INDEPENDENT) continue;
        switch (v->type) {
        case MODEL_REAL: I->m.r[v->index] = v->start; break;
        case MODEL_INTEGER: I->m.i[v->index] = (int32_t)v->start; break;
        case MODEL_BOOLEAN: I->m.b[v->index] = v->start != 0.0; break;
        }
    }
    I->m.time = 0.0;
    I->start_time = 0.0;
    I->stop_time = 0.0;
    I->stop_time_defined = false;
    I->dirty = true;
    I->discrete_changed = false;
    I->h_last = 0.0;
    I->last_successful_time = 0.0;
    if (MI->n_event_indicators) memset(I->ei_sign, 0, MI->n_event_indicators);
    if (MI->opaque_size) memset(I->m.opaque, 0, MI->opaque_size);
    I->sample_k = 0;
    I->sample_t0 = 0.0;
}

/* the generated table must be consistent with the array sizes */
static const char *check_model_info(void)
{
    size_t k;
    for (k = 0; k < MI->n_variables; k++) {
        const ModelVariable *v = &MI->variables[k];
        size_t n = v->type == MODEL_REAL ? MI->n_real
                   : v->type == MODEL_INTEGER ? MI->n_integer : MI->n_boolean;
        if (v->causality == MODEL_CAUSALITY_INDEPENDENT) continue;
        if (v->index >= n) return "a variable index is out of range";
        if (k > 0 && MI->variables[k - 1].vr >= v->vr) return "variables are not sorted by vr";
    }
    for (k = 0; k < MI->n_states; k++)
        if (MI->state_index[k] >= MI->n_real || MI->derivative_index[k] >= MI->n_real)
            return "a state index is out of range";
    for (k = 0; k < MI->n_event_indicators; k++)
        if (MI->event_indicator_index[k] >= MI->n_real)
            return "an event indicator index is out of range";
    if (MI->idx_cs_rtol >= MI->n_real || MI->idx_cs_atol >= MI->n_real ||
        MI->idx_cs_max_step >= MI->n_real)
        return "a solver parameter index is out of range";
    if (MI->sample && MI->idx_sample_period >= MI->n_real)
        return "the sample period index is out of range";
    return NULL;
}

static size_t at_least_1(size_t n) { return n > 0 ? n : 1; }

RtInstance *rt_instantiate(const char *fn, RtFmiVersion version, RtInterface kind,
                           const char *name, const char *token, RtLogFn log, void *log_env,
                           bool logging_on, void *(*calloc_fn)(size_t, size_t),
                           void (*free_fn)(void *))
{
    RtInstance *I;
    const char *bad;
    size_t k, nr = at_least_1(MI->n_real), ni = at_least_1(MI->n_integer),
              nb = at_least_1(MI->n_boolean), nz = at_least_1(MI->n_event_indicators),
              nx = at_least_1(MI->n_states);
    const char *ecat = CATEGORY_NAMES[RT_LOG_STATUS_ERROR];
    if (!calloc_fn || !free_fn) {
        calloc_fn = calloc;
        free_fn = free;
    }
    if (!name) {
        log_raw(log, log_env, "", RT_ERROR, ecat, "%s: instanceName is NULL", fn);
        return NULL;
    }
    if (!token || strcmp(token, MI->instantiation_token) != 0) {
        log_raw(log, log_env, name, RT_ERROR, ecat,
                "%s: instantiation token '%s' does not match '%s' of model %s", fn,
                token ? token : "(NULL)", MI->instantiation_token, MI->model_name);
        return NULL;
    }
    bad = check_model_info();
    if (bad) {
        log_raw(log, log_env, name, RT_ERROR, ecat, "%s: inconsistent model tables: %s", fn, bad);
        return NULL;
    }
    I = (RtInstance *)calloc_fn(1, sizeof *I);
    if (!I) {
        log_raw(log, log_env, name, RT_ERROR, ecat, "%s: out of memory", fn);
        return NULL;
    }
    I->version = version;
    I->kind = kind;
    I->log = log;
    I->log_env = log_env;
    I->calloc_fn = calloc_fn;
    I->free_fn = free_fn;
    for (k = 0; k < RT_N_LOG_CATEGORIES; k++) I->category_on[k] = logging_on;
    I->name = (char *)calloc_fn(strlen(name) + 1, 1);
    I->m.r = (double *)calloc_fn(nr, sizeof(double));
    I->m.i = (int32_t *)calloc_fn(ni, sizeof(int32_t));
    I->m.b = (bool *)calloc_fn(nb, sizeof(bool));
    I->r_save = (double *)calloc_fn(nr, sizeof(double));
    I->i_save = (int32_t *)calloc_fn(ni, sizeof(int32_t));
    I->b_save = (bool *)calloc_fn(nb, sizeof(bool));
    I->ei_sign = (signed char *)calloc_fn(nz, 1);
    I->ei_a = (double *)calloc_fn(nz, sizeof(double));
    I->ei_b = (double *)calloc_fn(nz, sizeof(double));
    I->ei_t = (double *)calloc_fn(nz, sizeof(double));
    I->x = (double *)calloc_fn(nx, sizeof(double));
    I->m.opaque = MI->opaque_size ? calloc_fn(1, MI->opaque_size) : NULL;
    if (!I->name || !I->m.r || !I->m.i || !I->m.b || !I->r_save || !I->i_save || !I->b_save ||
        !I->ei_sign || !I->ei_a || !I->ei_b || !I->ei_t || !I->x ||
        (MI->opaque_size && !I->m.opaque) ||
        dopri5_init(&I->ode, MI->n_states, calloc_fn) != 0) {
        log_raw(log, log_env, name, RT_ERROR, ecat, "%s: out of memory", fn);
        rt_free(I);
        return NULL;
    }
    I->ode.atol_scale = MI->state_nominal;   /* atol is per unit of each state's nominal */
    strcpy(I->name, name);
    reset_values(I);
    I->state = RT_INSTANTIATED;
    rt_log(I, RT_OK, RT_LOG_ALL, "%s: instance of %s (%s, %s)", fn, MI->model_name,
           version == RT_FMI3 ? "FMI 3.0" : "FMI 2.0",
           kind == RT_MODEL_EXCHANGE ? "Model Exchange" : "Co-Simulation");
    return I;
}

void rt_free(RtInstance *I)
{
    void (*free_fn)(void *);
    if (!I) return;
    free_fn = I->free_fn;
    dopri5_free(&I->ode, free_fn);
    if (I->m.opaque) free_fn(I->m.opaque);
    free_fn(I->x);
    free_fn(I->ei_t);
    free_fn(I->ei_b);
    free_fn(I->ei_a);
    free_fn(I->ei_sign);
    free_fn(I->b_save);
    free_fn(I->i_save);
    free_fn(I->r_save);
    free_fn(I->m.b);
    free_fn(I->m.i);
    free_fn(I->m.r);
    free_fn(I->name);
    free_fn(I);
}

RtStatus rt_set_debug_logging(RtInstance *I, const char *fn, bool on, size_t n,
                              const char *const categories[])
{
    size_t k, c;
    bool flags[RT_N_LOG_CATEGORIES];
    if (n == 0) {
        for (c = 0; c < RT_N_LOG_CATEGORIES; c++) I->category_on[c] = on;
        return RT_OK;
    }
    if (rt_check_ptr(I, fn, categories, "categories")) return RT_ERROR;
    memcpy(flags, I->category_on, sizeof flags);
    for (k = 0; k < n; k++) {
        if (!categories[k]) return fail(I, "%s: category %zu is NULL", fn, k);
        for (c = 0; c < RT_N_LOG_CATEGORIES; c++)
            if (strcmp(categories[k], CATEGORY_NAMES[c]) == 0) break;
        if (c == RT_N_LOG_CATEGORIES)
            return fail(I, "%s: unknown log category '%s' (known: logEvents, logStatusWarning, "
                           "logStatusError, logAll)",
                        fn, categories[k]);
        flags[c] = on;
    }
    memcpy(I->category_on, flags, sizeof flags);
    return RT_OK;
}

RtStatus rt_setup_experiment(RtInstance *I, const char *fn, bool tol_defined, double tol,
                             double start, bool stop_defined, double stop)
{
    if (rt_check_state(I, fn, RT_S_INST)) return RT_ERROR;
    if (!isfinite(start)) return fail(I, "%s: startTime %g is not finite", fn, start);
    if (stop_defined && !(stop >= start))
        return fail(I, "%s: stopTime %g is before startTime %g", fn, stop, start);
    if (tol_defined)
        rt_log(I, RT_OK, RT_LOG_ALL,
               "%s: tolerance %g noted; the Co-Simulation integrator uses cs_rtol", fn, tol);
    I->start_time = start;
    I->stop_time = stop;
    I->stop_time_defined = stop_defined;
    I->m.time = start;
    I->last_successful_time = start;
    I->dirty = true;
    return RT_OK;
}

RtStatus rt_enter_initialization_mode(RtInstance *I, const char *fn)
{
    if (rt_check_state(I, fn, RT_S_INST)) return RT_ERROR;
    I->state = RT_INITIALIZATION_MODE;
    I->dirty = true;
    return RT_OK;
}

static signed char sgn(double v) { return v > 0.0 ? 1 : (v < 0.0 ? -1 : 0); }

static void read_indicators(const RtInstance *I, double *z)
{
    size_t j;
    for (j = 0; j < MI->n_event_indicators; j++) z[j] = I->m.r[MI->event_indicator_index[j]];
}

static void reset_indicator_signs(RtInstance *I)
{
    size_t j;
    for (j = 0; j < MI->n_event_indicators; j++)
        I->ei_sign[j] = sgn(I->m.r[MI->event_indicator_index[j]]);
}

/* event update at the current time (model must be evaluated) */
static bool event_update(RtInstance *I, const char *fn, const char *why)
{
    bool changed = model_event_update(&I->m);
    model_evaluate(&I->m);
    I->dirty = false;
    I->discrete_changed = false;
    rt_log(I, RT_OK, RT_LOG_EVENTS, "%s: event (%s) at t = %.17g%s", fn, why, I->m.time,
           changed ? ", continuous states re-initialised" : "");
    return changed;
}

/* ---- sampled models -------------------------------------------------------- */

static double sample_period(const RtInstance *I) { return I->m.r[MI->idx_sample_period]; }

/* Work limits of one call: a DoStep (or a Model Exchange time jump) that needs more samples,
   or a DoStep that needs more internal integrator steps, than this is refused up front (a
   1e20 s step would otherwise overflow the int64 sample count, a 1e300 s step never end). */
#define RT_MAX_SAMPLES_PER_CALL 1e7
#define RT_MAX_INTERNAL_STEPS 1e7

static double sample_instant(const RtInstance *I, int64_t k)
{
    return I->sample_t0 + (double)k * sample_period(I);
}

/* Tolerance for "the importer's time t is the sample instant t_k" (k = I->sample_k).
 *
 * Importers commonly accumulate their communication points, t_(j+1) = t_j + h in double.  Each
 * addition rounds by at most u |t_j| (u = DBL_EPSILON / 2, the unit roundoff), and the roundings
 * do not cancel: inside one binade of t every addition of the same h rounds the same way.  After
 * N additions from t0 = 0 the error is at most u h (1 + 2 + ... + N) ~ N u |t| / 2
 * = N eps |t| / 4 (eps = DBL_EPSILON), i.e. it grows like N^2 eps Ts.  Measured (h = 1 ms,
 * 2 ms, 0.5 ms, 0.1 ms, 1/3 ms, 0.7 ms, 10 ms): at most 0.14 N eps |t|; after 10^6 steps
 * 1.7e-5 Ts, after 10^7 steps 1.6e-3 Ts (h = 1 ms: 1.7e-8 s and 1.6e-6 s).  The former
 * tolerance 1e-9 Ts + 4 eps |t| is exceeded after 11,636 steps at 1 ms; a fixed 1e-6 Ts would
 * be exceeded after 2.1e5 to 3.7e5 steps (same step sizes), so no fixed fraction of Ts that
 * is small at the start is safe for 10^6 .. 10^7 steps.
 *
 * A Co-Simulation importer reaches t_k with at most k additions (each DoStep covers at least one
 * sample), so N = k bounds the additions, and |t_j| <= max(|t0|, |t|) bounds every partial sum
 * (also for t0 != 0, where the bound is N u max(|t0|, |t|)).  The tolerance is that bound with
 * N = k, taken with eps instead of u / 2 (a factor 4 over the worst case; the measured errors
 * above stay below 0.12 of it, below 0.28 from t0 = 2e6 s),
 * plus 4 eps |t| for the FMU's own rounding of t0 + k Ts and the former floor 1e-9 Ts (which
 * alone decides near t = 0):
 *
 *     tol = 1e-9 Ts + (k + 4) eps max(|t0|, |t|),   at most Ts / 4.
 *
 * At 1 kHz from t0 = 0 that is 1.2e-12 s after 10^3 samples, 2.2e-7 s = 2.2e-4 Ts after 10^6
 * and 2.2e-5 s = 2.2e-2 Ts after 10^7.  It stays tight while few steps have been taken, and the
 * cap Ts / 4 (reached after about 3.4e7 samples) keeps every real timing error rejected at any
 * k: a skipped or repeated sample (|t - t_k| = Ts) and a point half-way between instants. The
 * sample instants themselves are always the FMU's own grid t0 + k Ts (sample_instant), never
 * the importer's t, so the FMU does not drift with the importer's rounding.  Model Exchange
 * uses the same tolerance for the event updates (an importer that steps with h >= Ts / 4
 * without hitting nextEventTime exactly stays inside it). */
static double sample_tol(const RtInstance *I, double t)
{
    const double ts = sample_period(I);
    const double tol = 1e-9 * ts + ((double)I->sample_k + 4.0) * DBL_EPSILON *
                                       fmax(fabs(I->sample_t0), fabs(t));
    return fmin(tol, 0.25 * ts);
}

/* the sample step at the current time (model evaluated afterwards) */
static void run_sample(RtInstance *I)
{
    ensure_evaluated(I);
    MI->sample(&I->m);
    model_evaluate(&I->m);
    I->dirty = false;
    I->sample_k++;
}

bool rt_next_event_time(const RtInstance *I, double *t)
{
    if (!MI->sample || I->kind != RT_MODEL_EXCHANGE) return false;
    *t = sample_instant(I, I->sample_k);
    return true;
}

RtStatus rt_exit_initialization_mode(RtInstance *I, const char *fn)
{
    char msg[512] = "";
    if (rt_check_state(I, fn, RT_S_INIT)) return RT_ERROR;
    if (MI->sample) {
        double ts = sample_period(I);
        if (!(ts > 0.0) || !isfinite(ts))
            return fail(I, "%s: the sample period %s = %g s must be positive", fn,
                        real_name(MI->idx_sample_period), ts);
        I->sample_t0 = I->m.time;
        I->sample_k = 0;
    }
    if (model_validate(&I->m, msg, sizeof msg) != 0) {
        msg[sizeof msg - 1] = '\0';
        return fail(I, "%s: invalid parameters: %s", fn, msg);
    }
    model_initialize(&I->m);
    model_evaluate(&I->m);
    I->dirty = false;
    I->discrete_changed = false;
    I->h_last = 0.0;
    I->last_successful_time = I->m.time;
    if (I->kind == RT_MODEL_EXCHANGE || I->event_mode_used) {
        I->state = RT_EVENT_MODE;
    } else {
        event_update(I, fn, "initial");
        I->state = RT_STEP;
    }
    reset_indicator_signs(I);
    return RT_OK;
}

RtStatus rt_terminate(RtInstance *I, const char *fn)
{
    if (rt_check_state(I, fn, RT_S_EVENT | RT_S_CONT | RT_S_STEP)) return RT_ERROR;
    ensure_evaluated(I);
    I->state = RT_TERMINATED;
    return RT_OK;
}

RtStatus rt_reset(RtInstance *I, const char *fn)
{
    (void)fn;
    reset_values(I);
    I->state = RT_INSTANTIATED;
    return RT_OK;
}

/* ------------------------------------------------------------------------ */
/* Model Exchange                                                            */

static RtStatus require_me(RtInstance *I, const char *fn)
{
    if (I->kind == RT_MODEL_EXCHANGE) return RT_OK;
    return fail(I, "%s: only for Model Exchange (this is a Co-Simulation instance)", fn);
}

static RtStatus check_count(RtInstance *I, const char *fn, const void *p, size_t n,
                            size_t expected, const char *what)
{
    if (n != expected)
        return fail(I, "%s: %zu %s given, the model has %zu", fn, n, what, expected);
    if (n > 0 && !p) return rt_check_ptr(I, fn, p, "array");
    return RT_OK;
}

RtStatus rt_set_time(RtInstance *I, const char *fn, double t)
{
    if (require_me(I, fn) || rt_check_state(I, fn, RT_S_EVENT | RT_S_CONT)) return RT_ERROR;
    if (!isfinite(t)) return fail(I, "%s: time %g is not finite", fn, t);
    if (memcmp(&I->m.time, &t, sizeof t) == 0) return RT_OK; /* same time: nothing to redo */
    I->m.time = t;
    I->dirty = true;
    return RT_OK;
}

RtStatus rt_set_continuous_states(RtInstance *I, const char *fn, const double x[], size_t nx)
{
    size_t j;
    if (require_me(I, fn) || rt_check_state(I, fn, RT_S_CONT)) return RT_ERROR;
    if (check_count(I, fn, x, nx, MI->n_states, "continuous states")) return RT_ERROR;
    for (j = 0; j < nx; j++)
        if (!isfinite(x[j]))
            return fail(I, "%s: state %s = %g is not a finite number", fn,
                        real_name(MI->state_index[j]), x[j]);
    for (j = 0; j < nx; j++) I->m.r[MI->state_index[j]] = x[j];
    I->dirty = true;
    return RT_OK;
}

static const unsigned S_ME_GET = RT_S_INIT | RT_S_EVENT | RT_S_CONT | RT_S_TERM | RT_S_ERR;

static RtStatus copy_out(RtInstance *I, const char *fn, double out[], size_t n, size_t expected,
                         const size_t *index, const char *what)
{
    size_t j;
    if (require_me(I, fn) || rt_check_state(I, fn, S_ME_GET)) return RT_ERROR;
    if (check_count(I, fn, out, n, expected, what)) return RT_ERROR;
    ensure_evaluated(I);
    for (j = 0; j < n; j++) out[j] = I->m.r[index[j]];
    return RT_OK;
}

RtStatus rt_get_continuous_states(RtInstance *I, const char *fn, double x[], size_t nx)
{
    return copy_out(I, fn, x, nx, MI->n_states, MI->state_index, "continuous states");
}

RtStatus rt_get_derivatives(RtInstance *I, const char *fn, double dx[], size_t nx)
{
    return copy_out(I, fn, dx, nx, MI->n_states, MI->derivative_index, "derivatives");
}

RtStatus rt_get_event_indicators(RtInstance *I, const char *fn, double z[], size_t nz)
{
    return copy_out(I, fn, z, nz, MI->n_event_indicators, MI->event_indicator_index,
                    "event indicators");
}

RtStatus rt_get_nominals(RtInstance *I, const char *fn, double nom[], size_t nx)
{
    size_t j;
    if (require_me(I, fn) || rt_check_state(I, fn, RT_S_INST | S_ME_GET)) return RT_ERROR;
    if (check_count(I, fn, nom, nx, MI->n_states, "continuous states")) return RT_ERROR;
    for (j = 0; j < nx; j++) nom[j] = MI->state_nominal ? MI->state_nominal[j] : 1.0;
    return RT_OK;
}

RtStatus rt_enter_event_mode(RtInstance *I, const char *fn)
{
    if (I->kind == RT_CO_SIMULATION) {
        if (!I->event_mode_used)
            return fail(I, "%s: event mode is not used by this Co-Simulation instance", fn);
        if (rt_check_state(I, fn, RT_S_STEP)) return RT_ERROR;
    } else if (rt_check_state(I, fn, RT_S_CONT)) {
        return RT_ERROR;
    }
    I->state = RT_EVENT_MODE;
    return RT_OK;
}

RtStatus rt_update_discrete_states(RtInstance *I, const char *fn, bool *states_changed)
{
    bool changed;
    if (rt_check_state(I, fn, RT_S_EVENT)) return RT_ERROR;
    ensure_evaluated(I);
    if (MI->sample && I->kind == RT_MODEL_EXCHANGE &&
        sample_instant(I, I->sample_k) <= I->m.time + sample_tol(I, I->m.time)) {
        const double ts = sample_period(I);
        const double n_skip = (I->m.time - sample_instant(I, I->sample_k)) / ts;
        if (!(n_skip <= RT_MAX_SAMPLES_PER_CALL))
            return fail(I, "%s: time %.17g s is %.6g sample periods (%s = %.17g s) past the next "
                           "sample instant %.17g s, more than the limit of %.0f samples per call",
                        fn, I->m.time, n_skip, real_name(MI->idx_sample_period), ts,
                        sample_instant(I, I->sample_k), RT_MAX_SAMPLES_PER_CALL);
        run_sample(I);
        rt_log(I, RT_OK, RT_LOG_EVENTS, "%s: sample %lld at t = %.17g", fn,
               (long long)(I->sample_k - 1), I->m.time);
        /* an importer that skipped instants: the next one after the current time */
        while (sample_instant(I, I->sample_k) <= I->m.time + sample_tol(I, I->m.time))
            I->sample_k++;
    }
    changed = event_update(I, fn, "event mode");
    if (states_changed) *states_changed = changed;
    return RT_OK;
}

RtStatus rt_enter_continuous_time_mode(RtInstance *I, const char *fn)
{
    if (require_me(I, fn) || rt_check_state(I, fn, RT_S_EVENT)) return RT_ERROR;
    I->state = RT_CONTINUOUS_TIME_MODE;
    return RT_OK;
}

RtStatus rt_completed_integrator_step(RtInstance *I, const char *fn, bool *enter_event_mode,
                                      bool *terminate)
{
    if (require_me(I, fn) || rt_check_state(I, fn, RT_S_CONT)) return RT_ERROR;
    if (enter_event_mode) *enter_event_mode = false;
    if (terminate) *terminate = false;
    return RT_OK;
}

/* ------------------------------------------------------------------------ */
/* Co-Simulation                                                             */

RtStatus rt_enter_step_mode(RtInstance *I, const char *fn)
{
    if (I->kind != RT_CO_SIMULATION) return fail(I, "%s: only for Co-Simulation", fn);
    if (rt_check_state(I, fn, RT_S_EVENT)) return RT_ERROR;
    ensure_evaluated(I);
    I->discrete_changed = false; /* handled in event mode */
    reset_indicator_signs(I);
    I->state = RT_STEP;
    return RT_OK;
}

/* right-hand side for the integrator: evaluates the model at (t, x) */
static int model_rhs(void *ctx, double t, const double *x, double *dx)
{
    RtInstance *I = (RtInstance *)ctx;
    size_t j;
    int bad = 0;
    I->m.time = t;
    for (j = 0; j < MI->n_states; j++) I->m.r[MI->state_index[j]] = x[j];
    model_evaluate(&I->m);
    for (j = 0; j < MI->n_states; j++) {
        dx[j] = I->m.r[MI->derivative_index[j]];
        if (!isfinite(dx[j])) bad = 1;
    }
    return bad;
}

/* any indicator changed sign with respect to its reference sign */
static bool crossed(const RtInstance *I, const double *z)
{
    size_t j;
    for (j = 0; j < MI->n_event_indicators; j++)
        if (I->ei_sign[j] != 0 && sgn(z[j]) != I->ei_sign[j]) return true;
    return false;
}

/* evaluate the model at time t on the dense output of the last step; z = indicators */
static void evaluate_dense(RtInstance *I, double t, double *z)
{
    size_t j;
    dopri5_dense(&I->ode, t, I->x);
    I->m.time = t;
    for (j = 0; j < MI->n_states; j++) I->m.r[MI->state_index[j]] = I->x[j];
    model_evaluate(&I->m);
    read_indicators(I, z);
}

/* Locate the first crossing in [ta, tb]: ga = indicators at ta (no crossing),
   gb = at tb (crossing).  Illinois with a bisection safeguard.  Returns the
   right end of the final bracket; gb then holds the indicators there. */
static double locate_event(RtInstance *I, double ta, double tb, double *ga, double *gb)
{
    const size_t nz = MI->n_event_indicators;
    double wa = 1.0, wb = 1.0, tol = 1e-12 * fmax(1.0, fabs(tb));
    int side = 0, slow = 0, iter;
    for (iter = 0; iter < 300 && tb - ta > tol; iter++) {
        double w = tb - ta, tau = INFINITY;
        size_t j;
        if (slow < 2) {
            for (j = 0; j < nz; j++) {
                double fa, fb;
                if (I->ei_sign[j] == 0 || sgn(gb[j]) == I->ei_sign[j]) continue;
                fa = wa * ga[j];
                fb = wb * gb[j];
                if (fa != fb) tau = fmin(tau, ta + w * fa / (fa - fb));
            }
        }
        if (!isfinite(tau) || tau <= ta || tau >= tb) tau = ta + 0.5 * w;
        if (slow >= 2) {
            tau = ta + 0.5 * w;
            slow = 0;
        }
        tau = fmin(fmax(tau, ta + 0.25 * tol), tb - 0.25 * tol);
        evaluate_dense(I, tau, I->ei_t);
        if (crossed(I, I->ei_t)) {
            tb = tau;
            memcpy(gb, I->ei_t, nz * sizeof(double));
            wb = 1.0;
            if (side == -1) wa *= 0.5;
            side = -1;
        } else {
            ta = tau;
            memcpy(ga, I->ei_t, nz * sizeof(double));
            wa = 1.0;
            if (side == 1) wb *= 0.5;
            side = 1;
        }
        slow = (tb - ta > 0.5 * w) ? slow + 1 : 0;
    }
    return tb;
}

/* Integrate the continuous states from t to tend (inputs held), with state-event
   location; the model holds the solution at tend on success. */
static RtStatus integrate(RtInstance *I, const char *fn, double t, double tend)
{
    const size_t nx = MI->n_states, nz = MI->n_event_indicators;
    const double rtol = I->m.r[MI->idx_cs_rtol], atol = I->m.r[MI->idx_cs_atol],
                 hmax = I->m.r[MI->idx_cs_max_step];
    double tcur, *ga = I->ei_a, *gb = I->ei_b;
    unsigned long n_events = 0;
    double n_steps = 0.0;
    size_t j;

    for (j = 0; j < nx; j++) I->x[j] = I->m.r[MI->state_index[j]];
    if (dopri5_start(&I->ode, model_rhs, I, t, I->x) != 0) {
        I->state = RT_ERROR_STATE;
        return fail(I, "%s: derivatives are not finite at t = %.17g", fn, t);
    }
    read_indicators(I, ga);
    tcur = t;
    while (tcur < tend) {
        double hs = I->h_last > 0.0 ? I->h_last : dopri5_initial_step(&I->ode, rtol, atol, hmax);
        double hnext = hs, hmin = 64.0 * DBL_EPSILON * fmax(1.0, fabs(tcur));
        int rc;
        if (++n_steps > RT_MAX_INTERNAL_STEPS) {
            I->state = RT_ERROR_STATE;
            I->dirty = true;
            return fail(I, "%s: more than %.0f internal integrator steps in one step (t = %.17g, "
                           "step end %.17g)",
                        fn, RT_MAX_INTERNAL_STEPS, tcur, tend);
        }
        rc = dopri5_step(&I->ode, model_rhs, I, tcur, tend, rtol, atol, hmax, hmin, &hs, &hnext);
        if (rc != 0) {
            I->state = RT_ERROR_STATE;
            I->dirty = true;
            return fail(I, "%s: integration failed at t = %.17g (%s)", fn, tcur,
                        rc == 1 ? "step size below minimum" : "derivatives not finite");
        }
        I->h_last = hnext;
        read_indicators(I, gb); /* the model holds the evaluation at (t1, y1) */
        if (nz > 0 && crossed(I, gb)) {
            double te = locate_event(I, tcur, I->ode.t1, ga, gb);
            bool changed;
            evaluate_dense(I, te, gb);
            for (j = 0; j < nz; j++) /* triggered: reference undetermined */
                I->ei_t[j] = (I->ei_sign[j] != 0 && sgn(gb[j]) != I->ei_sign[j]) ? 1.0 : 0.0;
            changed = event_update(I, fn, "state event");
            (void)changed;
            for (j = 0; j < nz; j++)
                I->ei_sign[j] = I->ei_t[j] != 0.0 ? 0 : sgn(I->m.r[MI->event_indicator_index[j]]);
            for (j = 0; j < nx; j++) I->x[j] = I->m.r[MI->state_index[j]];
            if (dopri5_start(&I->ode, model_rhs, I, te, I->x) != 0) {
                I->state = RT_ERROR_STATE;
                return fail(I, "%s: derivatives are not finite after the event at t = %.17g",
                            fn, te);
            }
            read_indicators(I, ga);
            tcur = te;
            if (++n_events > 10000) {
                I->state = RT_ERROR_STATE;
                return fail(I, "%s: more than 10000 events in one step (t = %.17g)", fn, te);
            }
        } else {
            for (j = 0; j < nz; j++) {
                signed char s = sgn(gb[j]);
                if (s != 0) I->ei_sign[j] = s;
            }
            memcpy(ga, gb, nz * sizeof(double));
            tcur = I->ode.t1;
            dopri5_advance(&I->ode);
        }
    }
    return RT_OK;
}

/* Error unless h (> 0) is an integer multiple n of Ts and t the next sample instant (within
   sample_tol).  The multiple is checked to a relative 1e-9 plus 2 eps max(|t|, |t + h|): an
   importer that forms h as the difference of two rounded points (FMPy: h = t0 + (j + 1) dt - t_j)
   passes an h off by the roundings of both points, up to eps |t| (at t = 10^4 s that is
   2.2e-12 s, 2.2e-9 of a 1 ms period, which the relative 1e-9 alone rejected). */
static RtStatus check_sampled_step(RtInstance *I, const char *fn, double t, double h,
                                   int64_t *n)
{
    const double ts = sample_period(I), n_real = floor(h / ts + 0.5);
    const double tk = sample_instant(I, I->sample_k);
    const double h_tol = 1e-9 * h + 2.0 * DBL_EPSILON * fmax(fabs(t), fabs(t + h));
    const char *name = real_name(MI->idx_sample_period);
    if (!(h / ts <= RT_MAX_SAMPLES_PER_CALL + 0.5))
        return fail(I, "%s: communication step %.17g s needs %.6g samples of %s = %.17g s, more "
                       "than the limit of %.0f samples per DoStep",
                    fn, h, h / ts, name, ts, RT_MAX_SAMPLES_PER_CALL);
    if (!(n_real >= 1.0) || fabs(h - n_real * ts) > h_tol)
        return fail(I, "%s: communication step %.17g s is not an integer multiple of the sample "
                       "period %s = %.17g s (h/%s = %.12g)",
                    fn, h, name, ts, name, h / ts);
    if (fabs(t - tk) > sample_tol(I, t))
        return fail(I, "%s: currentCommunicationPoint %.17g s is not the next sample instant "
                       "%.17g s (t0 + k %s, k = %lld)",
                    fn, t, tk, name, (long long)I->sample_k);
    *n = (int64_t)n_real;
    return RT_OK;
}

/* DoStep of a sampled model: h = n Ts; the samples at t, t + Ts, ..., t + (n - 1) Ts,
   continuous states (if any) integrated between them.  Every sample runs at the FMU's own
   instant t_k = t0 + k Ts (model.h: m->time = t_k), also the first one, whose t matched t_k
   only within sample_tol: the model sees the exact grid, whatever the importer's rounding. The
   integration starts from the importer's t and ends at its t + h. */
static RtStatus sampled_step(RtInstance *I, const char *fn, double t, double tend, int64_t n)
{
    double tstart = t;
    int64_t j;
    for (j = 0; j < n; j++) {
        double tnext = j + 1 == n ? tend : sample_instant(I, I->sample_k + 1);
        I->m.time = sample_instant(I, I->sample_k);
        run_sample(I);
        if (MI->n_states > 0 || MI->n_event_indicators > 0) {
            I->m.time = tstart;
            if (integrate(I, fn, tstart, tnext)) return RT_ERROR;
        }
        tstart = tnext;
    }
    I->m.time = tend;
    I->dirty = true; /* time moved: outputs computed from time are re-evaluated on demand */
    I->last_successful_time = tend;
    return RT_OK;
}

RtStatus rt_do_step(RtInstance *I, const char *fn, double t, double h)
{
    const double rtol = I->m.r[MI->idx_cs_rtol], atol = I->m.r[MI->idx_cs_atol],
                 hmax = I->m.r[MI->idx_cs_max_step];
    double tend;
    int64_t n_samples = 0;

    if (I->kind != RT_CO_SIMULATION) return fail(I, "%s: only for Co-Simulation", fn);
    if (rt_check_state(I, fn, RT_S_STEP)) return RT_ERROR;
    if (!isfinite(t) || !isfinite(h) || h < 0.0)
        return fail(I, "%s: invalid communication step (t = %g, h = %g)", fn, t, h);
    if (fabs(t - I->m.time) > 1e-9 * fmax(1.0, fabs(I->m.time)))
        return fail(I, "%s: currentCommunicationPoint %.17g does not match the time %.17g of "
                       "the FMU",
                    fn, t, I->m.time);
    if (!(rtol > 0.0) || !(atol > 0.0) || !(hmax > 0.0) || !isfinite(rtol) ||
        !isfinite(atol) || !isfinite(hmax))
        return fail(I, "%s: solver parameters must be positive (cs_rtol = %g, cs_atol = %g, "
                       "cs_max_step = %g)",
                    fn, rtol, atol, hmax);
    if (MI->sample && h > 0.0 && check_sampled_step(I, fn, t, h, &n_samples)) return RT_ERROR;
    if ((MI->n_states > 0 || MI->n_event_indicators > 0) && !(h / hmax <= RT_MAX_INTERNAL_STEPS))
        return fail(I, "%s: communication step %.17g s needs at least %.6g internal steps of "
                       "cs_max_step = %.17g s, more than the limit of %.0f per DoStep",
                    fn, h, h / hmax, hmax, RT_MAX_INTERNAL_STEPS);
    tend = t + h;
    I->m.time = t;
    if (I->discrete_changed) {
        ensure_evaluated(I);
        event_update(I, fn, "discrete input or parameter change");
        reset_indicator_signs(I);
    }
    if (h == 0.0) {
        ensure_evaluated(I);
        I->last_successful_time = t;
        return RT_OK;
    }
    if (MI->sample) return sampled_step(I, fn, t, tend, n_samples);
    if (integrate(I, fn, t, tend)) return RT_ERROR;

    I->m.time = tend;
    I->dirty = false;
    I->last_successful_time = tend;
    return RT_OK;
}

/* ------------------------------------------------------------------------ */
/* FMU state                                                                 */

#define FMU_STATE_MAGIC 0x45584f53u /* "EXOS" */
#define SERIAL_FORMAT_VERSION 3u
static const char SERIAL_MAGIC[8] = {'E', 'X', 'O', 'F', 'M', 'U', 'S', 'T'};

typedef struct {
    uint32_t magic;
    RtInterface kind;
    RtState state;
    double time, h_last, last_successful_time, start_time;
    bool dirty, discrete_changed;
    int64_t sample_k;
    double sample_t0;
    double *r;
    int32_t *i;
    bool *b;
    signed char *ei_sign;
    unsigned char *opaque;   /* model memory (NULL when opaque_size is 0) */
} RtFmuState;

static void fmu_state_free(RtInstance *I, RtFmuState *s)
{
    s->magic = 0;
    if (s->opaque) I->free_fn(s->opaque);
    I->free_fn(s->ei_sign);
    I->free_fn(s->b);
    I->free_fn(s->i);
    I->free_fn(s->r);
    I->free_fn(s);
}

static RtFmuState *fmu_state_new(RtInstance *I)
{
    RtFmuState *s = (RtFmuState *)I->calloc_fn(1, sizeof *s);
    if (!s) return NULL;
    s->r = (double *)I->calloc_fn(at_least_1(MI->n_real), sizeof(double));
    s->i = (int32_t *)I->calloc_fn(at_least_1(MI->n_integer), sizeof(int32_t));
    s->b = (bool *)I->calloc_fn(at_least_1(MI->n_boolean), sizeof(bool));
    s->ei_sign = (signed char *)I->calloc_fn(at_least_1(MI->n_event_indicators), 1);
    s->opaque = MI->opaque_size ? (unsigned char *)I->calloc_fn(1, MI->opaque_size) : NULL;
    if (!s->r || !s->i || !s->b || !s->ei_sign || (MI->opaque_size && !s->opaque)) {
        fmu_state_free(I, s);
        return NULL;
    }
    s->magic = FMU_STATE_MAGIC;
    return s;
}

static void fmu_state_capture(const RtInstance *I, RtFmuState *s)
{
    s->kind = I->kind;
    s->state = I->state;
    s->time = I->m.time;
    s->h_last = I->h_last;
    s->last_successful_time = I->last_successful_time;
    s->start_time = I->start_time;
    s->dirty = I->dirty;
    s->discrete_changed = I->discrete_changed;
    s->sample_k = I->sample_k;
    s->sample_t0 = I->sample_t0;
    if (MI->opaque_size) memcpy(s->opaque, I->m.opaque, MI->opaque_size);
    if (MI->n_real) memcpy(s->r, I->m.r, MI->n_real * sizeof(double));
    if (MI->n_integer) memcpy(s->i, I->m.i, MI->n_integer * sizeof(int32_t));
    if (MI->n_boolean) memcpy(s->b, I->m.b, MI->n_boolean * sizeof(bool));
    if (MI->n_event_indicators) memcpy(s->ei_sign, I->ei_sign, MI->n_event_indicators);
}

static RtStatus check_fmu_state(RtInstance *I, const char *fn, const RtFmuState *s)
{
    if (!s) return rt_check_ptr(I, fn, s, "FMUstate");
    if (s->magic != FMU_STATE_MAGIC) return fail(I, "%s: not an FMU state of this FMU", fn);
    if (s->kind != I->kind)
        return fail(I, "%s: the FMU state belongs to a %s instance", fn,
                    s->kind == RT_MODEL_EXCHANGE ? "Model Exchange" : "Co-Simulation");
    return RT_OK;
}

RtStatus rt_get_fmu_state(RtInstance *I, const char *fn, void **state)
{
    RtFmuState *s;
    if (rt_check_ptr(I, fn, state, "FMUstate")) return RT_ERROR;
    s = (RtFmuState *)*state;
    if (s) {
        if (check_fmu_state(I, fn, s)) return RT_ERROR;
    } else {
        s = fmu_state_new(I);
        if (!s) return fail(I, "%s: out of memory", fn);
    }
    fmu_state_capture(I, s);
    *state = s;
    return RT_OK;
}

RtStatus rt_set_fmu_state(RtInstance *I, const char *fn, const void *state)
{
    const RtFmuState *s = (const RtFmuState *)state;
    if (check_fmu_state(I, fn, s)) return RT_ERROR;
    I->state = s->state;
    I->m.time = s->time;
    I->h_last = s->h_last;
    I->last_successful_time = s->last_successful_time;
    I->start_time = s->start_time;
    I->dirty = s->dirty;
    I->discrete_changed = s->discrete_changed;
    I->sample_k = s->sample_k;
    I->sample_t0 = s->sample_t0;
    if (MI->opaque_size) memcpy(I->m.opaque, s->opaque, MI->opaque_size);
    if (MI->n_real) memcpy(I->m.r, s->r, MI->n_real * sizeof(double));
    if (MI->n_integer) memcpy(I->m.i, s->i, MI->n_integer * sizeof(int32_t));
    if (MI->n_boolean) memcpy(I->m.b, s->b, MI->n_boolean * sizeof(bool));
    if (MI->n_event_indicators) memcpy(I->ei_sign, s->ei_sign, MI->n_event_indicators);
    return RT_OK;
}

RtStatus rt_free_fmu_state(RtInstance *I, const char *fn, void **state)
{
    RtFmuState *s;
    if (rt_check_ptr(I, fn, state, "FMUstate")) return RT_ERROR;
    s = (RtFmuState *)*state;
    if (!s) return RT_OK;
    if (s->magic != FMU_STATE_MAGIC) return fail(I, "%s: not an FMU state of this FMU", fn);
    fmu_state_free(I, s);
    *state = NULL;
    return RT_OK;
}

static void fmu_state_copy(RtFmuState *d, const RtFmuState *s)
{
    d->kind = s->kind;
    d->state = s->state;
    d->time = s->time;
    d->h_last = s->h_last;
    d->last_successful_time = s->last_successful_time;
    d->start_time = s->start_time;
    d->dirty = s->dirty;
    d->discrete_changed = s->discrete_changed;
    d->sample_k = s->sample_k;
    d->sample_t0 = s->sample_t0;
    if (MI->opaque_size) memcpy(d->opaque, s->opaque, MI->opaque_size);
    if (MI->n_real) memcpy(d->r, s->r, MI->n_real * sizeof(double));
    if (MI->n_integer) memcpy(d->i, s->i, MI->n_integer * sizeof(int32_t));
    if (MI->n_boolean) memcpy(d->b, s->b, MI->n_boolean * sizeof(bool));
    if (MI->n_event_indicators) memcpy(d->ei_sign, s->ei_sign, MI->n_event_indicators);
}

/* The checks a restored (deserialized) state passes before it may replace anything: the
   runtime's own fields finite and in range, every parameter, input and continuous state
   finite and inside its declared min/max, and, once initialised, the model's physical
   validity (model_validate) and its memory (validate_memory hook: indices, counters). */
static RtStatus validate_fmu_state(RtInstance *I, const char *fn, const RtFmuState *s)
{
    char msg[512] = "";
    ModelData m;
    size_t k;
    const bool initialised = s->state != RT_INSTANTIATED && s->state != RT_INITIALIZATION_MODE;
    if (!isfinite(s->time) || !isfinite(s->last_successful_time) || !isfinite(s->start_time) ||
        !isfinite(s->sample_t0))
        return fail(I, "%s: restored state has a non-finite time (time = %g, start = %g, "
                       "last step = %g, sample origin = %g)",
                    fn, s->time, s->start_time, s->last_successful_time, s->sample_t0);
    if (!(s->h_last >= 0.0) || !isfinite(s->h_last))
        return fail(I, "%s: restored state has an invalid integrator step size %g", fn,
                    s->h_last);
    if (s->sample_k < 0)
        return fail(I, "%s: restored state has a negative sample index %lld", fn,
                    (long long)s->sample_k);
    for (k = 0; k < MI->n_variables; k++) {
        const ModelVariable *v = &MI->variables[k];
        double x;
        if (v->causality != MODEL_CAUSALITY_PARAMETER && v->causality != MODEL_CAUSALITY_INPUT &&
            !v->is_state)
            continue;
        if (v->type == MODEL_REAL)
            x = s->r[v->index];
        else if (v->type == MODEL_INTEGER)
            x = (double)s->i[v->index];
        else
            continue;
        if (!isfinite(x))
            return fail(I, "%s: restored state has %s = %g, not a finite number", fn, v->name, x);
        if (v->is_state && v->causality != MODEL_CAUSALITY_PARAMETER &&
            v->causality != MODEL_CAUSALITY_INPUT)
            continue; /* a state: finite is enough */
        if ((v->has_min && x < v->min) || (v->has_max && x > v->max))
            return fail(I, "%s: restored state has %s = %.17g outside [%g, %g]", fn, v->name, x,
                        v->has_min ? v->min : -HUGE_VAL, v->has_max ? v->max : HUGE_VAL);
    }
    if (!initialised) return RT_OK;
    if (MI->sample) {
        const double ts = s->r[MI->idx_sample_period];
        if (!(ts > 0.0) || !isfinite(ts))
            return fail(I, "%s: restored state has the sample period %s = %g s", fn,
                        real_name(MI->idx_sample_period), ts);
    }
    m.time = s->time;
    m.r = s->r;
    m.i = s->i;
    m.b = s->b;
    m.opaque = s->opaque;
    if (model_validate(&m, msg, sizeof msg) != 0) {
        msg[sizeof msg - 1] = '\0';
        return fail(I, "%s: restored state has invalid parameters: %s", fn, msg);
    }
    if (MI->validate_memory && MI->validate_memory(&m, msg, sizeof msg) != 0) {
        msg[sizeof msg - 1] = '\0';
        return fail(I, "%s: restored state has invalid model memory: %s", fn, msg);
    }
    return RT_OK;
}

/* serialized layout (native byte order):
   header: magic[8], u32 format version, u32 interface, u64 token hash,
           u64 n_real, n_integer, n_boolean, n_event_indicators, opaque_size, u64 total size,
           u64 checksum (FNV-1a 64 over the body)
   body:   i32 state, u8 dirty, u8 discrete_changed, f64 time, h_last,
           last_successful_time, start_time, i64 sample_k, f64 sample_t0,
           f64 r[], i32 i[], u8 b[], i8 ei_sign[], u8 opaque[opaque_size] */
#define SERIAL_HEADER (8 + 4 + 4 + 8 + 7 * 8)

#define FNV1A64_OFFSET 1469598103934665603ull
#define FNV1A64_PRIME 1099511628211ull

static uint64_t token_hash(void)
{
    uint64_t h = FNV1A64_OFFSET; /* FNV-1a */
    const char *p;
    for (p = MI->instantiation_token; *p; p++) {
        h ^= (unsigned char)*p;
        h *= FNV1A64_PRIME;
    }
    return h;
}

/* 64-bit FNV-1a of n bytes */
static uint64_t fnv1a64(const unsigned char *p, size_t n)
{
    uint64_t h = FNV1A64_OFFSET;
    size_t k;
    for (k = 0; k < n; k++) {
        h ^= p[k];
        h *= FNV1A64_PRIME;
    }
    return h;
}

static size_t serial_size(void)
{
    return SERIAL_HEADER + 4 + 2 + 6 * 8 + MI->n_real * 8 + MI->n_integer * 4 + MI->n_boolean +
           MI->n_event_indicators + MI->opaque_size;
}

static unsigned char *put(unsigned char *p, const void *v, size_t n)
{
    memcpy(p, v, n);
    return p + n;
}

static const unsigned char *get(const unsigned char *p, void *v, size_t n)
{
    memcpy(v, p, n);
    return p + n;
}

RtStatus rt_serialized_size(RtInstance *I, const char *fn, const void *state, size_t *size)
{
    if (check_fmu_state(I, fn, (const RtFmuState *)state)) return RT_ERROR;
    if (rt_check_ptr(I, fn, size, "size")) return RT_ERROR;
    *size = serial_size();
    return RT_OK;
}

RtStatus rt_serialize(RtInstance *I, const char *fn, const void *state, unsigned char *bytes,
                      size_t size)
{
    const RtFmuState *s = (const RtFmuState *)state;
    unsigned char *p = bytes, *sum_at;
    uint32_t u32;
    uint64_t u64;
    int32_t st;
    unsigned char flag;
    size_t k;
    if (check_fmu_state(I, fn, s)) return RT_ERROR;
    if (rt_check_ptr(I, fn, bytes, "serializedState")) return RT_ERROR;
    if (size < serial_size())
        return fail(I, "%s: buffer of %zu bytes, the state needs %zu", fn, size, serial_size());
    p = put(p, SERIAL_MAGIC, 8);
    u32 = SERIAL_FORMAT_VERSION;
    p = put(p, &u32, 4);
    u32 = (uint32_t)s->kind;
    p = put(p, &u32, 4);
    u64 = token_hash();
    p = put(p, &u64, 8);
    u64 = MI->n_real;
    p = put(p, &u64, 8);
    u64 = MI->n_integer;
    p = put(p, &u64, 8);
    u64 = MI->n_boolean;
    p = put(p, &u64, 8);
    u64 = MI->n_event_indicators;
    p = put(p, &u64, 8);
    u64 = MI->opaque_size;
    p = put(p, &u64, 8);
    u64 = serial_size();
    p = put(p, &u64, 8);
    sum_at = p;
    u64 = 0;
    p = put(p, &u64, 8); /* checksum, filled in below */
    st = (int32_t)s->state;
    p = put(p, &st, 4);
    flag = s->dirty;
    p = put(p, &flag, 1);
    flag = s->discrete_changed;
    p = put(p, &flag, 1);
    p = put(p, &s->time, 8);
    p = put(p, &s->h_last, 8);
    p = put(p, &s->last_successful_time, 8);
    p = put(p, &s->start_time, 8);
    p = put(p, &s->sample_k, 8);
    p = put(p, &s->sample_t0, 8);
    if (MI->n_real) p = put(p, s->r, MI->n_real * 8);
    for (k = 0; k < MI->n_integer; k++) p = put(p, &s->i[k], 4);
    for (k = 0; k < MI->n_boolean; k++) {
        flag = s->b[k];
        p = put(p, &flag, 1);
    }
    for (k = 0; k < MI->n_event_indicators; k++) p = put(p, &s->ei_sign[k], 1);
    if (MI->opaque_size) p = put(p, s->opaque, MI->opaque_size);
    u64 = fnv1a64(bytes + SERIAL_HEADER, (size_t)(p - (bytes + SERIAL_HEADER)));
    (void)put(sum_at, &u64, 8);
    return RT_OK;
}

RtStatus rt_deserialize(RtInstance *I, const char *fn, const unsigned char *bytes, size_t size,
                        void **state)
{
    const unsigned char *p = bytes;
    char magic[8];
    uint32_t version, kind;
    uint64_t hash, nr, ni, nb, nz, no, total, sum;
    int32_t st;
    unsigned char flag;
    RtFmuState *s, *old;
    size_t k;
    if (rt_check_ptr(I, fn, bytes, "serializedState") || rt_check_ptr(I, fn, state, "FMUstate"))
        return RT_ERROR;
    if (size < SERIAL_HEADER)
        return fail(I, "%s: %zu bytes is too short for a serialized FMU state", fn, size);
    p = get(p, magic, 8);
    if (memcmp(magic, SERIAL_MAGIC, 8) != 0)
        return fail(I, "%s: not a serialized FMU state (bad magic)", fn);
    p = get(p, &version, 4);
    if (version != SERIAL_FORMAT_VERSION)
        return fail(I, "%s: serialized format version %u, expected %u", fn, (unsigned)version,
                    SERIAL_FORMAT_VERSION);
    p = get(p, &kind, 4);
    if (kind != (uint32_t)I->kind)
        return fail(I, "%s: the serialized state belongs to a %s instance", fn,
                    kind == RT_MODEL_EXCHANGE ? "Model Exchange" : "Co-Simulation");
    p = get(p, &hash, 8);
    if (hash != token_hash())
        return fail(I, "%s: the serialized state belongs to another model or model version", fn);
    p = get(p, &nr, 8);
    p = get(p, &ni, 8);
    p = get(p, &nb, 8);
    p = get(p, &nz, 8);
    p = get(p, &no, 8);
    p = get(p, &total, 8);
    p = get(p, &sum, 8);
    if (nr != MI->n_real || ni != MI->n_integer || nb != MI->n_boolean ||
        nz != MI->n_event_indicators || no != MI->opaque_size)
        return fail(I, "%s: serialized sizes do not match the model", fn);
    if (total != serial_size() || size != serial_size())
        return fail(I, "%s: serialized state has %zu bytes, expected %zu", fn, size,
                    serial_size());
    if (fnv1a64(bytes + SERIAL_HEADER, size - SERIAL_HEADER) != sum)
        return fail(I, "%s: serialized state is corrupt (checksum mismatch over its %zu body "
                       "bytes)",
                    fn, size - SERIAL_HEADER);
    p = get(p, &st, 4);
    if (st < 0 || st >= (int32_t)RT_N_STATES)
        return fail(I, "%s: serialized state has an invalid mode %d", fn, (int)st);
    old = (RtFmuState *)*state;
    if (old && check_fmu_state(I, fn, old)) return RT_ERROR;
    /* decoded into a fresh state and validated before anything is replaced */
    s = fmu_state_new(I);
    if (!s) return fail(I, "%s: out of memory", fn);
    s->kind = I->kind;
    s->state = (RtState)st;
    p = get(p, &flag, 1);
    s->dirty = flag != 0;
    p = get(p, &flag, 1);
    s->discrete_changed = flag != 0;
    p = get(p, &s->time, 8);
    p = get(p, &s->h_last, 8);
    p = get(p, &s->last_successful_time, 8);
    p = get(p, &s->start_time, 8);
    p = get(p, &s->sample_k, 8);
    p = get(p, &s->sample_t0, 8);
    if (MI->n_real) p = get(p, s->r, MI->n_real * 8);
    for (k = 0; k < MI->n_integer; k++) p = get(p, &s->i[k], 4);
    for (k = 0; k < MI->n_boolean; k++) {
        p = get(p, &flag, 1);
        s->b[k] = flag != 0;
    }
    for (k = 0; k < MI->n_event_indicators; k++) {
        signed char c;
        p = get(p, &c, 1);
        s->ei_sign[k] = c > 0 ? 1 : (c < 0 ? -1 : 0);
    }
    if (MI->opaque_size) p = get(p, s->opaque, MI->opaque_size);
    (void)p;
    if (validate_fmu_state(I, fn, s)) {
        fmu_state_free(I, s);
        return RT_ERROR;
    }
    if (old) {
        fmu_state_copy(old, s);
        fmu_state_free(I, s);
        s = old;
    }
    *state = s;
    return RT_OK;
}

/* ------------------------------------------------------------------------ */
/* directional derivatives                                                   */

static bool is_derivative(size_t index)
{
    size_t j;
    for (j = 0; j < MI->n_states; j++)
        if (MI->derivative_index[j] == index) return true;
    return false;
}

static RtStatus check_unknowns_knowns(RtInstance *I, const char *fn, const uint32_t unknown[],
                                      size_t n_unknown, const uint32_t known[], size_t n_known)
{
    size_t k;
    for (k = 0; k < n_unknown; k++) {
        const ModelVariable *v = find_var(unknown[k]);
        if (!v || is_time(unknown[k], v))
            return fail(I, "%s: unknown value reference %u", fn, unknown[k]);
        if (v->type != MODEL_REAL ||
            !(v->causality == MODEL_CAUSALITY_OUTPUT || is_derivative(v->index)))
            return fail(I, "%s: vr %u (%s) is not an output or a state derivative", fn,
                        unknown[k], v->name);
    }
    for (k = 0; k < n_known; k++) {
        const ModelVariable *v = find_var(known[k]);
        if (!v || is_time(known[k], v))
            return fail(I, "%s: unknown value reference %u (as a known)", fn, known[k]);
        if (v->type != MODEL_REAL ||
            !(v->is_state || v->causality == MODEL_CAUSALITY_INPUT ||
              v->causality == MODEL_CAUSALITY_PARAMETER))
            return fail(I, "%s: vr %u (%s) is not a state, an input or a parameter", fn,
                        known[k], v->name);
    }
    return RT_OK;
}

/* out = J * seed by central differences; arguments checked, model evaluated.
   Every variable value is restored exactly afterwards (the saved copy of the
   r, i and b arrays is written back), so the call has no side effect. */
static void central_difference(RtInstance *I, const uint32_t unknown[], size_t n_unknown,
                               const uint32_t known[], size_t n_known, const double seed[],
                               double out[])
{
    const double c = cbrt(DBL_EPSILON);
    double eps = INFINITY;
    size_t k;
    for (k = 0; k < n_known; k++) {
        if (seed[k] != 0.0) {
            double x = I->m.r[find_var(known[k])->index];
            eps = fmin(eps, c * fmax(1.0, fabs(x)) / fabs(seed[k]));
        }
    }
    if (!isfinite(eps)) { /* zero seed */
        for (k = 0; k < n_unknown; k++) out[k] = 0.0;
        return;
    }
    save_values(I);
    for (k = 0; k < n_known; k++) I->m.r[find_var(known[k])->index] += eps * seed[k];
    model_evaluate(&I->m);
    for (k = 0; k < n_unknown; k++) out[k] = I->m.r[find_var(unknown[k])->index];
    restore_values(I);
    for (k = 0; k < n_known; k++) I->m.r[find_var(known[k])->index] -= eps * seed[k];
    model_evaluate(&I->m);
    for (k = 0; k < n_unknown; k++)
        out[k] = (out[k] - I->m.r[find_var(unknown[k])->index]) / (2.0 * eps);
    restore_values(I); /* original values, bit for bit */
}

static RtStatus derivative_checks(RtInstance *I, const char *fn, const uint32_t unknown[],
                                  size_t n_unknown, const uint32_t known[], size_t n_known,
                                  const double seed[], size_t n_seed, const double sens[])
{
    size_t k;
    if (rt_check_state(I, fn, RT_S_INIT | RT_S_EVENT | RT_S_CONT | RT_S_STEP | RT_S_TERM))
        return RT_ERROR;
    if ((n_unknown && !unknown) || (n_known && !known) || (n_seed && !seed) ||
        ((n_unknown || n_known) && !sens))
        return fail(I, "%s: NULL array argument", fn);
    if (check_unknowns_knowns(I, fn, unknown, n_unknown, known, n_known)) return RT_ERROR;
    for (k = 0; k < n_seed; k++)
        if (!isfinite(seed[k])) return fail(I, "%s: seed[%zu] = %g is not finite", fn, k, seed[k]);
    ensure_evaluated(I);
    return RT_OK;
}

RtStatus rt_directional_derivative(RtInstance *I, const char *fn, const uint32_t unknown[],
                                   size_t n_unknown, const uint32_t known[], size_t n_known,
                                   const double seed[], double sensitivity[])
{
    if (derivative_checks(I, fn, unknown, n_unknown, known, n_known, seed, n_known,
                          sensitivity))
        return RT_ERROR;
    if (n_unknown == 0) return RT_OK;
    central_difference(I, unknown, n_unknown, known, n_known, seed, sensitivity);
    return RT_OK;
}

RtStatus rt_adjoint_derivative(RtInstance *I, const char *fn, const uint32_t unknown[],
                               size_t n_unknown, const uint32_t known[], size_t n_known,
                               const double seed[], double sensitivity[])
{
    double *col;
    size_t j, k;
    if (derivative_checks(I, fn, unknown, n_unknown, known, n_known, seed, n_unknown,
                          sensitivity))
        return RT_ERROR;
    if (n_known == 0) return RT_OK;
    col = (double *)I->calloc_fn(at_least_1(n_unknown), sizeof(double));
    if (!col) return fail(I, "%s: out of memory", fn);
    for (j = 0; j < n_known; j++) {
        const double one = 1.0;
        double acc = 0.0;
        central_difference(I, unknown, n_unknown, &known[j], 1, &one, col);
        for (k = 0; k < n_unknown; k++) acc += seed[k] * col[k];
        sensitivity[j] = acc;
    }
    I->free_fn(col);
    return RT_OK;
}
