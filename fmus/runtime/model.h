/*
 * model.h - the interface between a physical model and the FMI runtime.
 *
 * A model (fmus/models/<Model>/model.c) is pure C99 equations: it never sees
 * FMI types, never allocates, has no globals and does no I/O (docs/architecture.md,
 * contract 2).  All of its data lives in a ModelData that the runtime owns,
 * one per FMU instance, so any number of instances run side by side.
 *
 * Variables are declared once, in fmus/models/<Model>/manifest.toml.  codegen
 * turns the manifest into a generated header "model_vars.h" (index enums
 * R_<name>, I_<name>, B_<name> into the r/i/b arrays, counts, the variable
 * table) and "model_vars.c" (the ModelInfo of this model).  A model includes
 * "model_vars.h" and reads/writes m->r[R_theta_p] and so on.
 *
 * Every model defines the four functions declared at the end of this file.
 */
#ifndef EXO_MODEL_H
#define EXO_MODEL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

typedef enum { MODEL_REAL = 0, MODEL_INTEGER = 1, MODEL_BOOLEAN = 2 } ModelType;

typedef enum {
    MODEL_CAUSALITY_PARAMETER = 0,
    MODEL_CAUSALITY_CALCULATED_PARAMETER = 1,
    MODEL_CAUSALITY_INPUT = 2,
    MODEL_CAUSALITY_OUTPUT = 3,
    MODEL_CAUSALITY_LOCAL = 4,
    MODEL_CAUSALITY_INDEPENDENT = 5
} ModelCausality;

typedef enum {
    MODEL_VARIABILITY_CONSTANT = 0,
    MODEL_VARIABILITY_FIXED = 1,
    MODEL_VARIABILITY_TUNABLE = 2,
    MODEL_VARIABILITY_DISCRETE = 3,
    MODEL_VARIABILITY_CONTINUOUS = 4
} ModelVariability;

/* One row of the generated variable table (one per manifest variable). */
typedef struct {
    const char *name;
    uint32_t vr;               /* value reference, the same in FMI 2.0 and 3.0; 0 is time */
    ModelType type;
    ModelCausality causality;
    ModelVariability variability;
    size_t index;              /* index into the r, i or b array of ModelData */
    bool has_min, has_max;
    double min, max;           /* declared bounds (checked on every set) */
    double start;              /* start value (booleans: 0/1) */
    bool is_state;             /* a continuous state */
} ModelVariable;

/* Instance data.  The runtime allocates r, i, b with the sizes of ModelInfo, and opaque
   with ModelInfo.opaque_size bytes (NULL when the size is 0): the model's own memory (a
   controller keeps its firmware state struct there, manifest key [model] memory).  The
   runtime zeroes it at instantiation and reset and includes it, byte for byte, in the FMU
   state (get/set/serialize); the model initialises it in model_initialize. */
typedef struct {
    double time;
    double *r;
    int32_t *i;
    bool *b;
    void *opaque;
} ModelData;

/* Generated per model (model_vars.c). */
typedef struct {
    const char *model_name;
    const char *instantiation_token;   /* fmi2 GUID / fmi3 instantiationToken */
    size_t n_real, n_integer, n_boolean;
    size_t n_variables;
    const ModelVariable *variables;    /* sorted by value reference */
    size_t n_states;
    const size_t *state_index;         /* r-index of each continuous state */
    const size_t *derivative_index;    /* r-index of each state derivative */
    size_t n_event_indicators;
    const size_t *event_indicator_index; /* r-index of each event indicator variable */
    const double *state_nominal;       /* nominal of each state (NULL: all 1) */
    /* r-indices of the runtime's own Co-Simulation solver parameters (appended to every
       manifest by codegen): relative tolerance, absolute tolerance, maximum step. */
    size_t idx_cs_rtol, idx_cs_atol, idx_cs_max_step;
    /* size in bytes of the model memory ModelData.opaque (0: none; manifest [model] memory) */
    size_t opaque_size;
    /* sampled (discrete-time) models (manifest [model] sample_period): r-index of the fixed
       parameter that holds the sample period Ts, and the model's sample step (model_sample);
       sample == NULL for models without a sample period */
    size_t idx_sample_period;
    void (*sample)(ModelData *m);
    /* optional, for models with a model memory (manifest [model] memory, key validate):
       checks the memory's internal fields (indices, counters, window lengths) of a restored
       FMU state, as model_validate_memory below; NULL when the manifest names none */
    int (*validate_memory)(const ModelData *m, char *msg, size_t len);
} ModelInfo;

extern const ModelInfo model_info;

/* ---- implemented by each model (fmus/models/<Model>/model.c) ---------------- */

/* Called when initialization mode is left, after all start values and user-set
   parameters/inputs are in place: compute calculated parameters and consistent
   initial values of states that are not given exactly (may do nothing). */
void model_initialize(ModelData *m);

/* Physical validity of parameters beyond declared min/max (e.g. inertia > 0,
   a geometry that closes).  Return 0 when valid; otherwise write a message that
   names the variable and the reason into msg (at most len bytes) and return 1. */
int model_validate(const ModelData *m, char *msg, size_t len);

/* The equations: from m->time, states, inputs and parameters compute every state
   derivative, output and local variable, event indicators included (variables
   marked event_indicator in the manifest; a sign change of one is a state event).
   Must be a pure function of that data (the runtime calls it at perturbed states
   for directional derivatives). */
void model_evaluate(ModelData *m);

/* Discrete update at an event (state event or a change of a discrete input).
   Return true when continuous states were changed (re-initialised). */
bool model_event_update(ModelData *m);

/* ---- implemented by sampled models only (manifest [model] sample_period) -------- */

/* The sample step at the instant t_k = t_start + k Ts (m->time = t_k), k = 0, 1, ...:
   read the inputs (their values at t_k), advance the model memory and the discrete
   variables by one sample and write the outputs, which then hold until t_(k+1).
   Co-Simulation: DoStep(t, h) with h an integer multiple of Ts runs the samples at the
   instants in [t, t + h), with the inputs set before the call.  Model Exchange: the
   runtime announces t_k as the next time event and runs the sample in the event update
   at t_k.  model_evaluate must not change the model memory (it may be called any number
   of times between samples). */
void model_sample(ModelData *m);

/* ---- optional, for models with a model memory (manifest memory = { ..., validate = "f" }) - */

/* The function the manifest names (the controllers: model_validate_memory).  Called on a deserialized FMU state of an initialised instance, before it is accepted: check
   the model memory's internal fields that index arrays or count (a window length, a phase),
   so that a corrupted state cannot make the model read or write out of bounds.  Return 0 when
   valid; otherwise write a message naming the field and its range into msg and return 1. */
int model_validate_memory(const ModelData *m, char *msg, size_t len);

#endif /* EXO_MODEL_H */
