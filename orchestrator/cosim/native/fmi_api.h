/*
 * fmi_api.h - the FMI calls the native master makes, as one table of FMI 2.0-typed function
 * pointers per FMU.  An FMI 2.0 FMU fills it with its own exports; an FMI 3.0 FMU with the
 * adapters of fmi3_adapter.c, which call its fmi3* functions (the master's loop is written
 * once, against this table).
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
} Fmi2Api;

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
