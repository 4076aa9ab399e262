/* vsamc_adapter.h - model memory of the VSA-MC controller FMUs (firmware/controllers/Vsamc*).
 *
 * The FMU runtime allocates one VsamcAdapterMemory per instance (manifest [model] memory) and keeps
 * it in the FMU state; it holds what a joint controller board holds between two control
 * interrupts: the parameters, the controller state and the last outputs of
 * firmware/control/vsamc_controller.h.
 */
#ifndef VSAMC_ADAPTER_H
#define VSAMC_ADAPTER_H

#include "vsamc_controller.h"

typedef struct {
    vsamc_params params;
    vsamc_ctl_state state;
    vsamc_outputs out;
    float phi_equiv;   /* n phi / (2 pi) of the last sample (VSA-MC Eq. 8) */
} VsamcAdapterMemory;

#endif /* VSAMC_ADAPTER_H */
