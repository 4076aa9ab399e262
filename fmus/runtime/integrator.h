/*
 * integrator.h - embedded Dormand-Prince 5(4) integrator with adaptive step
 * size and dense output, used by the Co-Simulation interface of the runtime.
 *
 * The integrator knows nothing about FMI or the model: it advances
 * dx/dt = f(t, x) through a callback.  Event location lives in runtime.c;
 * it uses dopri5_dense() to evaluate the solution inside an accepted step.
 */
#ifndef EXO_INTEGRATOR_H
#define EXO_INTEGRATOR_H

#include <stdbool.h>
#include <stddef.h>

/* Right-hand side: write f(t, x) into dx.  Return 0 on success, non-zero when
   the derivatives cannot be computed (the step is then rejected and retried
   with a smaller step size). */
typedef int (*Dopri5Rhs)(void *ctx, double t, const double *x, double *dx);

typedef struct {
    size_t n;            /* number of states (may be 0) */
    double *block;       /* one allocation holding all the vectors below */
    double *k[7];        /* stage derivatives; k[0] = f(t0, y0), k[6] = f(t1, y1) (FSAL) */
    double *y0, *y1;     /* solution at the start and at the end of the last accepted step */
    double *ytmp;        /* stage argument */
    double *dense[5];    /* coefficients of the continuous extension of the last step */
    double t0, t1;       /* interval of the last accepted step */
    bool dense_ready;    /* dense[] computed for [t0, t1] */
    const double *atol_scale; /* per-state factor of atol (the states' nominals); NULL: 1 */
    /* statistics */
    unsigned long n_accepted, n_rejected, n_rhs;
} Dopri5;

/* Allocate the workspace for n states with calloc_fn (may be called with n = 0).
   Return 0 on success. */
int dopri5_init(Dopri5 *s, size_t n, void *(*calloc_fn)(size_t, size_t));
void dopri5_free(Dopri5 *s, void (*free_fn)(void *));

/* Start a new integration at (t, x): copies x into y0 and evaluates
   k[0] = f(t, x).  Return the callback's status. */
int dopri5_start(Dopri5 *s, Dopri5Rhs f, void *ctx, double t, const double *x);

/* Proposal for a first step size from the start point (after dopri5_start):
   0.01 * |x| / |f| in the weighted norm, bounded by max_step. */
double dopri5_initial_step(const Dopri5 *s, double rtol, double atol, double max_step);

/* Take one accepted step from (t0 = s->t1 of the previous step or the start
   point) of at most *h (updated to the size actually taken on return) and
   never beyond t_end.  Error control: the weighted RMS norm of the embedded
   error estimate, with weights atol nom_i + rtol * max(|y0_i|, |y1_i|) (nom_i =
   atol_scale[i], 1 without), must be
   <= 1.  *h_next receives the proposed size of the next step.  On return
   s->y1 holds the new solution and s->k[6] = f(t1, y1); the caller then calls
   dopri5_advance() to make the end point the start of the next step (FSAL).
   h_min: smallest step allowed before giving up.
   Return 0 on success, 1 if the step size fell below h_min, 2 if the rhs
   failed repeatedly. */
int dopri5_step(Dopri5 *s, Dopri5Rhs f, void *ctx, double t0, double t_end,
                double rtol, double atol, double max_step, double h_min,
                double *h, double *h_next);

/* Make (t1, y1, k[6]) the start point (t0, y0, k[0]) of the next step. */
void dopri5_advance(Dopri5 *s);

/* Evaluate the 4th-order continuous extension of the last accepted step at
   t in [t0, t1] into out (n values). */
void dopri5_dense(Dopri5 *s, double t, double *out);

#endif /* EXO_INTEGRATOR_H */
