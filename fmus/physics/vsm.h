/*
 * vsm.h - torque and stiffness of the variable stiffness mechanism (VSM).
 *
 * One source for every FMU that contains a VSM (the VSM FMU, the exoskeleton plant,
 * the VSA-MC joint).  Pure functions of a parameter struct: no globals, no allocation,
 * no I/O.  C99.
 *
 * Conventions (docs/architecture.md): deflection theta_d = theta_m / n - theta_p (thesis Eq. 4.15),
 * i.e. input-flange angle minus output-flange angle; a positive torque tau_vsm drives the
 * link (output flange) in the positive theta_p direction, so tau_vsm(theta_d > 0) > 0.
 *
 * Variants
 *   VSM_TYPE_POLYNOMIAL (1): the measured fit, thesis Eqs. 3.10 / 3.11.
 *   VSM_TYPE_GEOMETRIC  (2): the rubber-band section model, thesis Eqs. 3.1-3.9 with the
 *                            Jacobian of Appendix A (re-derived, see vsm.c), Table 3.1.
 *   VSM_TYPE_MAGNETIC   (3): the magnetic coupler of the VSA-MC paper, Eqs. 6-11, with
 *                            push-through (slip) to the next pole pair.
 */
#ifndef EXO_VSM_H
#define EXO_VSM_H

#include <stddef.h>

enum { VSM_TYPE_POLYNOMIAL = 1, VSM_TYPE_GEOMETRIC = 2, VSM_TYPE_MAGNETIC = 3 };

/* Thesis Eq. 3.10: tau = c3 theta_d^3 + c2 theta_d^2 + c1 theta_d + c0 (N m, theta_d in rad). */
typedef struct {
    double c3, c2, c1, c0;
} VsmPolyParams;

/* Thesis Table 3.1, one section (Fig. 3.5) times N sections (Eq. 3.1). */
typedef struct {
    int n_sections;     /* N [-] */
    double k_s;         /* band stiffness [N/m] (4 N/mm = 4000 N/m) */
    double f0;          /* band pretension F0 at zero deflection [N] */
    double l13;         /* L_{1-3}: distance between the input-flange pulleys 1 and 3 [m] */
    double l1;          /* l_1: radius of the output pulley (2) circle [m] */
    double l3;          /* l_3: offset of the pulley 1-3 line from the flange centre [m] */
    double r_pulley;    /* R: pulley radius [m] */
} VsmGeomParams;

/* VSA-MC paper Eqs. 6-11.
 * 100 % deflection (the maximum torque, where the coupler pushes through; Fig. 9) lies at
 *   phi_100 = full_pitch 2 pi / n,   so that Eq. 8 reads phi_bar = n phi / (2 pi full_pitch).
 * full_pitch = 1 is Eq. 8 as printed (100 % one pole pitch 2 pi/n from the stable position;
 * default).  full_pitch = 0.5 reads "the rotor pole exactly between the stator magnets" as half a
 * pitch, pi/n.  The curve repeats every 2 phi_100 (the next stable position after a push-through).
 * The choice and its reasons: fmus/models/README.md, "Magnetic coupler". */
typedef struct {
    int n_poles;        /* n: number of poles (Eq. 8); n_poles/2 pole pairs */
    double full_pitch;  /* phi_100 in pole pitches 2 pi/n, in (0, 1] (1: Eq. 8 as printed) */
    double tau_max_a;   /* tau_max at Delta = 0, i.e. K / A^3 (Eq. 9) [N m] */
    double gap_a;       /* A: initial (minimal) equivalent gap (Eq. 9) [m] */
    double a, b, c, d;  /* cubic of the normalised torque (Eq. 7) [-] */
} VsmMagParams;

typedef struct {
    int type;           /* VSM_TYPE_* */
    VsmPolyParams poly;
    VsmGeomParams geom;
    VsmMagParams mag;
    double gap_delta;   /* Delta: additional air gap of the magnetic coupler (Eq. 9) [m] */
} VsmParams;

/* Torque and stiffness of one evaluation. */
typedef struct {
    double tau;         /* tau_vsm [N m] */
    double k;           /* k_vsm = d tau_vsm / d theta_d [N m/rad] */
} VsmOut;

/* ---- (a) polynomial fit, Eqs. 3.10 / 3.11 ------------------------------------------ */
double vsm_poly_torque(const VsmPolyParams *p, double theta_d);
double vsm_poly_stiffness(const VsmPolyParams *p, double theta_d);

/* ---- (b) geometric rubber-band model, Eqs. 3.1-3.9, Appendix A ------------------ */
/* Band segment lengths L_{1-2} = L1 and L_{2-3} = L3 (Eqs. 3.4 / 3.5). */
void vsm_geom_segments(const VsmGeomParams *p, double theta_d, double *len12, double *len23);
/* Band length P_i (Eq. 3.3, contact angles summing to 2 pi). */
double vsm_geom_band_length(const VsmGeomParams *p, double theta_d);
/* Elongation Delta P = P(theta_d) - P(0): zero at zero deflection, where F = F0 (Eq. 3.2). */
double vsm_geom_elongation(const VsmGeomParams *p, double theta_d);
/* Jacobian J = dP/dtheta_d [m/rad] (Eq. 3.6, Appendix A.1/A.2). */
double vsm_geom_jacobian(const VsmGeomParams *p, double theta_d);
/* dJ/dtheta_d [m/rad^2] (Appendix A.3/A.4, corrected, see vsm.c). */
double vsm_geom_jacobian_derivative(const VsmGeomParams *p, double theta_d);
/* tau_vsm = N F J with F = k_s Delta P + F0 (Eq. 3.8). */
double vsm_geom_torque(const VsmGeomParams *p, double theta_d);
/* K_vsm = k_s N (J^2 + Delta P J') + F0 J' N (Eq. 3.9). */
double vsm_geom_stiffness(const VsmGeomParams *p, double theta_d);
/* Shortest centre distance between pulley 2 and pulleys 1/3 over all theta_d [m]. */
double vsm_geom_min_centre_distance(const VsmGeomParams *p);

/* ---- (c) magnetic coupler, VSA-MC Eqs. 6-11 ------------------------------------- */
/* tau_max = K / (A + Delta)^3 with K = tau_max_a * A^3 (Eq. 9). */
double vsm_mag_tau_max(const VsmMagParams *p, double delta);
/* Equivalent deflection phi_bar = n phi / (2 pi full_pitch) (Eq. 8; 1 = 100 %). */
double vsm_mag_equiv_deflection(const VsmMagParams *p, double phi);
/* Pole-pair (slip) index k of a deflection: the pole pair whose stable equilibrium
   phi_bar = 2k is nearest, k = floor((phi_bar + 1) / 2).  phi_bar = +1 (100 %) already
   belongs to k = 1 (pushed through). */
int vsm_mag_pole_index(const VsmMagParams *p, double phi);
/* Normalised deflection relative to pole pair k: x = phi_bar - 2k, in [-1, 1) when k is
   vsm_mag_pole_index(phi). */
double vsm_mag_local_deflection(const VsmMagParams *p, double phi, int k);
/* Torque and stiffness (Eqs. 6, 7, 11) evaluated relative to pole pair k.  With
   k = vsm_mag_pole_index(phi) the torque is periodic in phi with period 2 phi_100
   = 4 pi full_pitch / n (full_pitch = 1: 2 pi / (n/2 pole pairs)) and jumps from +tau_max to
   -tau_max at |x| = 1 (slip).  Stiffness S = tau_max tau_bar'(x) n / (2 pi full_pitch) (Eq. 11). */
VsmOut vsm_mag_eval(const VsmMagParams *p, double delta, double phi, int k);
/* Slip hysteresis h (in units of x): the slip surface is |x| = 1 + h, so that at the
   located event |x| > 1 holds whichever side of the crossing the importer's event
   locator stops on (tolerance << h), and the slip update is idempotent (after a slip
   |x| = 1 - h).  The torque between |x| = 1 and 1 + h is the continued cubic (a
   relative change of about 1.5 h^2). */
#define VSM_MAG_SLIP_HYSTERESIS 1.0e-6
/* Event indicator of the slip boundary for pole pair k: (1 + h)^2 - x^2 (> 0 inside,
   0 at 100 % equivalent deflection (plus h), < 0 past it). */
double vsm_mag_slip_indicator(const VsmMagParams *p, double phi, int k);
/* Pole pair after a slip event: vsm_mag_pole_index(phi) when |x| > 1 relative to the
   engaged pole pair k, else k (no slip). */
int vsm_mag_slip_update(const VsmMagParams *p, double phi, int k);

/* ---- dispatch --------------------------------------------------------------------- */
/* Torque and stiffness of the selected variant.  pole_index is used by the magnetic
   variant only (pass vsm_mag_pole_index(...) for the memoryless periodic curve, or the
   index held in a discrete variable between events). */
VsmOut vsm_eval(const VsmParams *p, double theta_d, int pole_index);

/* Parameter validity of the selected variant.  Returns 0 when valid; otherwise writes a
   message naming the offending field (with the given name prefix for the manifest
   variable, e.g. "vsm_type", "k_s") and returns 1.  Names used: vsm_type, N_sections,
   k_s, F0, L13, l1, l3, R_pulley, mag_n_poles, mag_full_pitch, mag_tau_max_a, mag_gap_A, mag_gap_delta,
   mag_a/mag_b/mag_c/mag_d (the cubic must be finite). */
int vsm_validate(const VsmParams *p, char *msg, size_t len);

#endif /* EXO_VSM_H */
