/*
 * vsm_model_params.h - the VsmParams of a model that includes the shared VSM parameter
 * declarations (fmus/physics/vsm_parameters.toml and vsm_magnetic_shape.toml in its
 * manifest).  Include it after "model_vars.h": it reads the generated indices of those
 * shared variables, so the mapping from manifest variables to the physics module is
 * written once for every model that embeds a VSM.
 */
#ifndef EXO_VSM_MODEL_PARAMS_H
#define EXO_VSM_MODEL_PARAMS_H

#include "model.h"
#include "vsm.h"

static VsmParams vsm_params_from_model(const ModelData *m)
{
    VsmParams p;
    p.type = (int)m->i[I_vsm_type];
    p.poly.c3 = m->r[R_poly_c3];
    p.poly.c2 = m->r[R_poly_c2];
    p.poly.c1 = m->r[R_poly_c1];
    p.poly.c0 = m->r[R_poly_c0];
    p.geom.n_sections = (int)m->i[I_N_sections];
    p.geom.k_s = m->r[R_k_s];
    p.geom.f0 = m->r[R_F0];
    p.geom.l13 = m->r[R_L13];
    p.geom.l1 = m->r[R_l1];
    p.geom.l3 = m->r[R_l3];
    p.geom.r_pulley = m->r[R_R_pulley];
    p.mag.n_poles = (int)m->i[I_mag_n_poles];
    p.mag.full_pitch = m->r[R_mag_full_pitch];
    p.mag.tau_max_a = m->r[R_mag_tau_max_a];
    p.mag.gap_a = m->r[R_mag_gap_A];
    p.mag.a = m->r[R_mag_a];
    p.mag.b = m->r[R_mag_b];
    p.mag.c = m->r[R_mag_c];
    p.mag.d = m->r[R_mag_d];
    p.gap_delta = m->r[R_mag_gap_delta];
    return p;
}

#endif /* EXO_VSM_MODEL_PARAMS_H */
