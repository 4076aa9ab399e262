/* exo_adapter.h - model memory of the exoskeleton controller FMUs (firmware/controllers/<Name>).
 *
 * The FMU runtime allocates one ExoAdapterMemory per instance (manifest [model] memory) and
 * keeps it in the FMU state; it holds exactly what the DUE firmware holds between two control
 * interrupts: the parameters, the controller state and the last outputs of
 * firmware/control/exo_controller.h.
 */
#ifndef EXO_ADAPTER_H
#define EXO_ADAPTER_H

#include "exo_controller.h"

typedef struct {
    exo_params params;
    exo_state state;
    exo_outputs out;
} ExoAdapterMemory;

#endif /* EXO_ADAPTER_H */
