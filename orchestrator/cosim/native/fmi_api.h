/*
 * fmi_api.h - the FMI calls the native master makes, as one table of FMI 2.0-typed function
 * pointers per FMU.  An FMI 2.0 FMU fills it with its own exports; an FMI 3.0 FMU with the
 * adapters of fmi3_adapter.c, which call its fmi3* functions (the master's loop is written
 * once, against this table).  Messages name a call by the FMU's own function name
 * (ExoFmiCall: fmi2 names in master.c, fmi3 names from fmi3_adapter_call_name).
 */
#ifndef EXO_FMI_API_H
#define EXO_FMI_API_H

#include <stddef.h>

#include "fmi2FunctionTypes.h"

typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup_experiment;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2GetRealTYPE *get_real;
    fmi2GetIntegerTYPE *get_integer;
    fmi2GetBooleanTYPE *get_boolean;
    fmi2SetRealTYPE *set_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2SetBooleanTYPE *set_boolean;
    /* Model Exchange */
    fmi2SetTimeTYPE *set_time;
    fmi2SetContinuousStatesTYPE *set_states;
    fmi2GetContinuousStatesTYPE *get_states;
    fmi2GetNominalsOfContinuousStatesTYPE *get_nominals;
    fmi2GetDerivativesTYPE *get_derivatives;
    fmi2GetEventIndicatorsTYPE *get_event_indicators;
    fmi2EnterEventModeTYPE *enter_event_mode;
    fmi2NewDiscreteStatesTYPE *new_discrete_states;
    fmi2EnterContinuousTimeModeTYPE *enter_continuous_time_mode;
    fmi2CompletedIntegratorStepTYPE *completed_integrator_step;
    /* Co-Simulation */
    fmi2DoStepTYPE *do_step;
    /* after do_step returned fmi2Discard: did the FMU ask to terminate (fmi2Terminated), up
       to which time did it get (fmi2LastSuccessfulTime); optional in FMI 2.0 (NULL) */
    fmi2GetBooleanStatusTYPE *get_boolean_status;
    fmi2GetRealStatusTYPE *get_real_status;
    /* FMI 3.0 only (NULL for FMI 2.0): Float64 values of array variables, nvalues in all for
       the nvr value references (fmi3GetFloat64 / fmi3SetFloat64 with nValues) */
    fmi2Status (*get_real_array)(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 fmi2Real values[], size_t nvalues);
    fmi2Status (*set_real_array)(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Real values[], size_t nvalues);
} Fmi2Api;

/* The calls of the table, for messages: each FMI version names them by its own functions. */
typedef enum {
    EXO_CALL_INSTANTIATE,
    EXO_CALL_FREE_INSTANCE,
    EXO_CALL_SETUP_EXPERIMENT,
    EXO_CALL_ENTER_INIT,
    EXO_CALL_EXIT_INIT,
    EXO_CALL_TERMINATE,
    EXO_CALL_GET_REAL,
    EXO_CALL_GET_INTEGER,
    EXO_CALL_GET_BOOLEAN,
    EXO_CALL_SET_REAL,
    EXO_CALL_SET_INTEGER,
    EXO_CALL_SET_BOOLEAN,
    EXO_CALL_SET_TIME,
    EXO_CALL_SET_STATES,
    EXO_CALL_GET_STATES,
    EXO_CALL_GET_NOMINALS,
    EXO_CALL_GET_DERIVATIVES,
    EXO_CALL_GET_EVENT_INDICATORS,
    EXO_CALL_ENTER_EVENT_MODE,
    EXO_CALL_NEW_DISCRETE_STATES,
    EXO_CALL_ENTER_CONTINUOUS_TIME_MODE,
    EXO_CALL_COMPLETED_INTEGRATOR_STEP,
    EXO_CALL_DO_STEP,
    EXO_CALL_GET_BOOLEAN_STATUS,
    EXO_CALL_GET_REAL_STATUS,
    EXO_CALL_COUNT
} ExoFmiCall;

/* The FMI 3.0 function behind a call of the table (me: Model Exchange, else Co-Simulation),
   e.g. "fmi3DoStep" for EXO_CALL_DO_STEP. */
const char *fmi3_adapter_call_name(ExoFmiCall call, int me);

/* FMI 3.0: resolve the fmi3* functions of the FMU library `lib` for Model Exchange
 * (me != 0) or Co-Simulation, fill *api with the adapters and return the table the
 * instance needs (free with fmi3_adapter_unload), NULL when a function is missing (err:
 * "has no function <name>"). */
void *fmi3_adapter_load(void *lib, int me, Fmi2Api *api, char *err, size_t err_len);
void fmi3_adapter_unload(void *fns);

/* FMI 3.0 instantiation behind the FMI 2.0-typed table: resource_path is a directory path
 * (FMI 3.0), the logger receives the FMU's messages as fmi2 callbacks do (env = the
 * fmi2 componentEnvironment).  Returns the component the adapters take, NULL on failure
 * (the adapter's free_instance frees it). */
fmi2Component fmi3_adapter_instantiate(void *fns, const char *name, int me, const char *token,
                                       const char *resource_path, fmi2CallbackLogger logger,
                                       fmi2ComponentEnvironment env);

#endif /* EXO_FMI_API_H */
