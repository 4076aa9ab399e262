/*
 * runtime.h - the FMI-independent core of the FMU runtime (see runtime.c for
 * what is implemented).  fmi2.c and fmi3.c are thin layers that translate
 * the FMI 2.0 / FMI 3.0 calls into these functions.  Every function takes the
 * name of the calling FMI function (fn) for its log messages.
 */
#ifndef EXO_RUNTIME_H
#define EXO_RUNTIME_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "integrator.h"
#include "model.h"

/* Same numbering as fmi2Status and fmi3Status (OK .. Fatal). */
typedef enum { RT_OK = 0, RT_WARNING = 1, RT_DISCARD = 2, RT_ERROR = 3, RT_FATAL = 4 } RtStatus;

typedef enum { RT_FMI2 = 2, RT_FMI3 = 3 } RtFmiVersion;
typedef enum { RT_MODEL_EXCHANGE = 0, RT_CO_SIMULATION = 1 } RtInterface;

/* The states of the FMI state machines.  FMI 2.0 Co-Simulation "stepComplete"
   and FMI 3.0 "Step Mode" are RT_STEP. */
typedef enum {
    RT_INSTANTIATED = 0,
    RT_INITIALIZATION_MODE,
    RT_EVENT_MODE,
    RT_CONTINUOUS_TIME_MODE,
    RT_STEP,
    RT_TERMINATED,
    RT_ERROR_STATE,
    RT_N_STATES
} RtState;

/* bit masks of states, for the allowed-state checks */
#define RT_S(state) (1u << (state))
#define RT_S_INST RT_S(RT_INSTANTIATED)
#define RT_S_INIT RT_S(RT_INITIALIZATION_MODE)
#define RT_S_EVENT RT_S(RT_EVENT_MODE)
#define RT_S_CONT RT_S(RT_CONTINUOUS_TIME_MODE)
#define RT_S_STEP RT_S(RT_STEP)
#define RT_S_TERM RT_S(RT_TERMINATED)
#define RT_S_ERR RT_S(RT_ERROR_STATE)
#define RT_S_ANY (RT_S(RT_N_STATES) - 1u)

/* Log categories (declared in the modelDescription.xml by codegen). */
typedef enum {
    RT_LOG_EVENTS = 0,
    RT_LOG_STATUS_WARNING,
    RT_LOG_STATUS_ERROR,
    RT_LOG_ALL,
    RT_N_LOG_CATEGORIES
} RtLogCategory;

typedef void (*RtLogFn)(void *env, const char *instance_name, RtStatus status,
                        const char *category, const char *message);

typedef struct {
    RtFmiVersion version;
    RtInterface kind;
    RtState state;
    char *name;
    RtLogFn log;
    void *log_env;
    bool category_on[RT_N_LOG_CATEGORIES];
    void *(*calloc_fn)(size_t, size_t);
    void (*free_fn)(void *);
    bool event_mode_used;       /* FMI 3.0 Co-Simulation */

    ModelData m;
    bool dirty;                 /* inputs/states/time changed since the last model_evaluate */
    bool discrete_changed;      /* a discrete input changed: event update due (Co-Simulation) */
    double start_time, stop_time;
    bool stop_time_defined;

    /* Co-Simulation */
    Dopri5 ode;
    double h_last;              /* step size proposed for the next internal step (0: unknown) */
    double last_successful_time;
    signed char *ei_sign;       /* reference sign of each event indicator (0: undetermined) */
    double *ei_a, *ei_b, *ei_t; /* event-location scratch (n_event_indicators each) */
    double *x;                  /* states scratch (n_states) */

    /* sampled models (model_info.sample != NULL): the next sample instant not yet run is
       t_k = sample_t0 + sample_k * Ts; sample_t0 is the time when initialization mode was
       left */
    int64_t sample_k;
    double sample_t0;

    /* scratch copies of r, i, b (atomic sets, directional derivatives) */
    double *r_save;
    int32_t *i_save;
    bool *b_save;
} RtInstance;

/* ---- lifecycle ---------------------------------------------------------- */
RtInstance *rt_instantiate(const char *fn, RtFmiVersion version, RtInterface kind,
                           const char *name, const char *token, RtLogFn log, void *log_env,
                           bool logging_on, void *(*calloc_fn)(size_t, size_t),
                           void (*free_fn)(void *));
void rt_free(RtInstance *I);
RtStatus rt_set_debug_logging(RtInstance *I, const char *fn, bool on, size_t n,
                              const char *const categories[]);
RtStatus rt_setup_experiment(RtInstance *I, const char *fn, bool tol_defined, double tol,
                             double start, bool stop_defined, double stop);
RtStatus rt_enter_initialization_mode(RtInstance *I, const char *fn);
RtStatus rt_exit_initialization_mode(RtInstance *I, const char *fn);
RtStatus rt_terminate(RtInstance *I, const char *fn);
RtStatus rt_reset(RtInstance *I, const char *fn);

/* ---- helpers shared with the FMI layers ------------------------------- */
/* Log; errors always reach the logger, other messages obey the categories. */
void rt_log(const RtInstance *I, RtStatus status, RtLogCategory cat, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 4, 5)))
#endif
    ;
/* Error unless the instance's state is in mask (logs "fn: not allowed in state X"). */
RtStatus rt_check_state(RtInstance *I, const char *fn, unsigned mask);
/* Error if p is NULL (logs "fn: argument what is NULL"). */
RtStatus rt_check_ptr(const RtInstance *I, const char *fn, const void *p, const char *what);
const char *rt_state_name(const RtInstance *I);
/* Error for an FMI function the runtime does not support. */
RtStatus rt_unsupported(RtInstance *I, const char *fn, const char *why);

/* ---- variables ---------------------------------------------------------- */
RtStatus rt_get_real(RtInstance *I, const char *fn, const uint32_t vr[], size_t n, double v[]);
RtStatus rt_get_integer(RtInstance *I, const char *fn, const uint32_t vr[], size_t n,
                        int32_t v[]);
/* exactly one of vb (FMI 3.0) and vi (FMI 2.0) is non-NULL */
RtStatus rt_get_boolean(RtInstance *I, const char *fn, const uint32_t vr[], size_t n, bool vb[],
                        int vi[]);
RtStatus rt_set_real(RtInstance *I, const char *fn, const uint32_t vr[], size_t n,
                     const double v[]);
RtStatus rt_set_integer(RtInstance *I, const char *fn, const uint32_t vr[], size_t n,
                        const int32_t v[]);
RtStatus rt_set_boolean(RtInstance *I, const char *fn, const uint32_t vr[], size_t n,
                        const bool vb[], const int vi[]);

/* ---- Model Exchange ----------------------------------------------------- */
RtStatus rt_set_time(RtInstance *I, const char *fn, double t);
RtStatus rt_set_continuous_states(RtInstance *I, const char *fn, const double x[], size_t nx);
RtStatus rt_get_continuous_states(RtInstance *I, const char *fn, double x[], size_t nx);
RtStatus rt_get_derivatives(RtInstance *I, const char *fn, double dx[], size_t nx);
RtStatus rt_get_event_indicators(RtInstance *I, const char *fn, double z[], size_t nz);
RtStatus rt_get_nominals(RtInstance *I, const char *fn, double nom[], size_t nx);
RtStatus rt_enter_event_mode(RtInstance *I, const char *fn);
/* Event update: model_event_update; *states_changed = model reinitialised states. */
RtStatus rt_update_discrete_states(RtInstance *I, const char *fn, bool *states_changed);
RtStatus rt_enter_continuous_time_mode(RtInstance *I, const char *fn);
/* Model Exchange time events: true and *t = the next sample instant of a sampled model
   (announced as nextEventTime after each event update); false for other models. */
bool rt_next_event_time(const RtInstance *I, double *t);
RtStatus rt_completed_integrator_step(RtInstance *I, const char *fn, bool *enter_event_mode,
                                      bool *terminate);

/* ---- Co-Simulation ------------------------------------------------------ */
RtStatus rt_enter_step_mode(RtInstance *I, const char *fn);
RtStatus rt_do_step(RtInstance *I, const char *fn, double t, double h);

/* ---- FMU state ---------------------------------------------------------- */
RtStatus rt_get_fmu_state(RtInstance *I, const char *fn, void **state);
RtStatus rt_set_fmu_state(RtInstance *I, const char *fn, const void *state);
RtStatus rt_free_fmu_state(RtInstance *I, const char *fn, void **state);
RtStatus rt_serialized_size(RtInstance *I, const char *fn, const void *state, size_t *size);
RtStatus rt_serialize(RtInstance *I, const char *fn, const void *state, unsigned char *bytes,
                      size_t size);
RtStatus rt_deserialize(RtInstance *I, const char *fn, const unsigned char *bytes, size_t size,
                        void **state);

/* ---- derivatives -------------------------------------------------------- */
/* dv_unknown = J * dv_known, J = d unknowns / d knowns, by central differences. */
RtStatus rt_directional_derivative(RtInstance *I, const char *fn, const uint32_t unknown[],
                                   size_t n_unknown, const uint32_t known[], size_t n_known,
                                   const double seed[], double sensitivity[]);
/* sensitivity = J^T * seed (seed over unknowns, sensitivity over knowns). */
RtStatus rt_adjoint_derivative(RtInstance *I, const char *fn, const uint32_t unknown[],
                               size_t n_unknown, const uint32_t known[], size_t n_known,
                               const double seed[], double sensitivity[]);

#endif /* EXO_RUNTIME_H */
