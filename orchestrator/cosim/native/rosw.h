/*
 * rosw.h - a linearly implicit one-step integrator (Rosenbrock-W method) for the native
 * co-simulation master (orchestrator/cosim/native/master.c).
 *
 * Why a one-step method next to CVODE: a system with sampled controllers has a
 * right-hand side that jumps at every sample instant (the held controller outputs change).
 * A multistep method (CVODE's BDF) must restart at order 1 after every jump, so it never
 * reaches its efficient orders; a one-step method carries nothing across the jump but its
 * step size.  A Rosenbrock-W method solves one linear system per stage with
 * W = I - h gamma J and needs no Newton iteration; a W-method keeps its order for any
 * matrix J (E. Hairer, G. Wanner, Solving ODEs II, section IV.7), so the finite-difference
 * Jacobian is reused over many steps and sample instants and refreshed only when the error
 * control rejects a step or it is old.
 *
 * Method: ROS34PW2 of J. Rang and L. Angermann, "New Rosenbrock W-methods of order 3 for
 * partial differential algebraic equations of index 1", BIT Numer. Math. 45 (2005) 761-787:
 * 4 stages, order 3 for any W, embedded order 2, stiffly accurate, L-stable (R(inf) = 0).
 * Written in the form of Hairer & Wanner (IV.7.4'):
 *     (I - h gamma J) k_i = h f(t + a_i h, y + sum_j alpha_ij k_j)
 *                           + h J sum_j gamma_ij k_j + h^2 g_i f_t,
 *     y_new = y + sum_i b_i k_i,   error estimate sum_i (b_i - bhat_i) k_i,
 * with a_i = sum_j alpha_ij, g_i = gamma + sum_j gamma_ij and f_t the time derivative of f
 * (a difference quotient, made with the Jacobian).
 *
 * The LU factors of W (partial pivoting) are computed here: the systems are small.
 */
#ifndef EXO_ROSW_H
#define EXO_ROSW_H

#include <stddef.h>

#define ROSW_STAGES 4

/* Right-hand side f(t, y) -> ydot; returns 0, or < 0 for an unrecoverable error. */
typedef int (*RoswRhs)(double t, const double *y, double *ydot, void *user);

enum { ROSW_KIND_STAGES = 0, ROSW_KIND_ODE23S = 1 };

typedef struct {
    const char *name;
    int kind;                                 /* ROSW_KIND_*: the stage form below, or the
                                                 FSAL pair of Shampine & Reichelt */
    double gamma;
    double alpha[ROSW_STAGES][ROSW_STAGES];   /* strictly lower */
    double gam[ROSW_STAGES][ROSW_STAGES];     /* strictly lower (the diagonal is gamma) */
    double b[ROSW_STAGES], bhat[ROSW_STAGES];
    double a[ROSW_STAGES], g[ROSW_STAGES];    /* row sums (see above), filled by rosw_new */
    int order_embedded;                       /* q: step-size exponent 1 / (q + 1) */
} RoswTableau;

extern const RoswTableau ROSW_ROS34PW2;
/*
 * The modified Rosenbrock pair of MATLAB's ode23s (L. F. Shampine, M. W. Reichelt, "The
 * MATLAB ODE Suite", SIAM J. Sci. Comput. 18 (1997) 1-22, section 4.1): a W-method of order
 * 2, L-stable, with d = 1 / (2 + sqrt 2),
 *     W = I - h d J,  k1 = W^-1 (f(t, y) + h d f_t),
 *     k2 = W^-1 (f(t + h/2, y + h/2 k1) - k1) + k1,  y_new = y + h k2,
 *     k3 = W^-1 (f(t + h, y_new) - e32 (k2 - f1) - 2 (k1 - f0) + h d f_t),  e32 = 6 + sqrt 2,
 *     error estimate h/6 (k1 - 2 k2 + k3).
 * Its last evaluation is at (t + h, y_new), the point the next step starts from, so a step
 * costs two new evaluations of f where ROS34PW2 costs four (plus, in a co-simulation, the
 * evaluation at the end of a step that the event indicators and the next step need anyway).
 */
extern const RoswTableau ROSW_ROS23;

typedef struct {
    size_t n;
    RoswTableau tab;
    double rtol, atol, h_max;                 /* h_max 0: no limit */
    double *atol_v;                           /* per-state absolute tolerances (n), or NULL:
                                                 atol for every state */
    int jac_max_age;                          /* accepted steps a Jacobian is used for */
    /* state of the step-size control */
    double h_next;                            /* proposed size of the next step (0: none) */
    /* Jacobian and the factored iteration matrix */
    double *J, *ft;                           /* n x n column-major, n */
    double **Jcol;
    int jac_valid;
    long jac_age;                             /* accepted steps since J was made */
    double *W;                                /* LU factors of W, row-major (1/U_ii) */
    size_t *piv;                              /* row interchanges of the factors */
    double W_h;                               /* h the factors belong to (0: none) */
    /* work */
    double *k[ROSW_STAGES], *ystage, *fstage, *acc, *err, *ynew, *wt;
    /* counters */
    long n_rhs, n_steps, n_rejected, n_jac, n_lu;
    char error[256];
} Rosw;

/* Allocate for n states (n >= 1); returns NULL when out of memory. */
Rosw *rosw_new(size_t n, const RoswTableau *tab, double rtol, double atol, double h_max);
void rosw_free(Rosw *r);

/* Forget the Jacobian (the model changed, e.g. a parameter or a discrete state). */
void rosw_invalidate_jacobian(Rosw *r);

/*
 * CVODE's difference-quotient increments (cvLsDenseDQJac), used by rosw_jacobian and by the
 * master's CVODE Jacobian callback: the floor d_min = 1000 |h| eps n ||f||_wrms (1 when
 * ||f|| = 0), and for column j  d_j = max(sqrt(eps) |y_j|, d_min / w_j), w the error weights.
 */
double rosw_dq_floor(double h, size_t n, double fnorm);
double rosw_dq_increment(double y, double w, double floor);

/*
 * Difference-quotient Jacobian J = df/dy and f_t at (t, y) with f0 = f(t, y): column j from
 * f(t, y + d_j e_j) with CVODE's increment (cvLsDenseDQJac: d_j = max(sqrt(eps) |y_j|,
 * d_min w_j^-1), d_min = 1000 |h| eps n ||f0||, w the error weights), f_t from f(t + dt, y)
 * with dt = min(sqrt(eps) max(|t|, |h|), dt_max): the right-hand side is smooth on
 * [t, t + dt_max].  h: the step the matrix is for (r->h_next when 0).
 */
int rosw_jacobian(Rosw *r, RoswRhs f, void *user, double t, const double *y, const double *f0,
                  double h, double dt_max);

/*
 * One attempt of size h from (t, y) with f0 = f(t, y) and the current J: ynew (n) and the
 * weighted RMS norm of the error estimate (weights 1 / (rtol max(|y|, |ynew|) + atol)) in
 * *err_norm (INFINITY when a stage value is not finite).  The result is in r->ynew.
 * Returns 0, or < 0 when f failed.
 */
int rosw_attempt(Rosw *r, RoswRhs f, void *user, double t, const double *y, const double *f0,
                 double h, double *err_norm);

/*
 * One accepted adaptive step from (t, y) (y is replaced by the new state), of at most
 * h_limit (the distance to the next stop: the step ends exactly there when it reaches it).
 * f0 = f(t, y).  The Jacobian is made at (t, y) when there is none or it is older than
 * jac_max_age steps, and remade once when the error test fails with an old one.
 * *h_taken: the size of the accepted step.  Returns 0, or < 0 with r->error set (f failed,
 * or the step size fell below the round-off limit).
 */
int rosw_step(Rosw *r, RoswRhs f, void *user, double t, double *y, const double *f0,
              double h_limit, double *h_taken);

/*
 * Continuous extension of the last attempt (of size h from y0, accepted or not): the state
 * at t + s h, 0 <= s <= 1, into out (n).  The ode23s pair has one (Shampine & Reichelt 1997,
 * MATLAB's ntrp23s, order 2 like the solution: y0 + h (s (1 - s) k1 + s (s - 2 d) k2) /
 * (1 - 2 d), equal to ynew at s = 1); returns 0, or -1 for ROS34PW2, which has none here.
 */
int rosw_dense(const Rosw *r, const double *y0, double h, double s, double *out);

#endif
