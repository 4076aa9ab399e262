/*
 * bench_fmu.c - cost of the plant FMU's derivative call and of a 10 s Co-Simulation run,
 * next to the floor: the model's own equation function called directly in a loop.
 * All three are measured in this one process, one after the other, so their ratios are
 * meaningful on a noisy machine.  Built and run by bench/bench_fmu.py.
 *
 * usage: bench_fmu <path/to/ExoskeletonPlant.so> <n_calls>
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"
#include "model.h"
#include "model_vars.h"

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env; (void)status; (void)category;
    fprintf(stderr, "[%s] %s\n", name, message);
}

#define LOAD(h, name) \
    name##TYPE *p_##name = (name##TYPE *)dlsym(h, #name); \
    if (!p_##name) { fprintf(stderr, "missing %s\n", #name); return 2; }

int main(int argc, char **argv) {
    if (argc < 3) { fprintf(stderr, "usage: %s FMU.so N\n", argv[0]); return 2; }
    long n = atol(argv[2]);
    volatile double sink = 0.0;

    /* ---- floor: model_evaluate on a ModelData, no FMI in between ---------------------- */
    double r[N_REAL > 0 ? N_REAL : 1];
    int32_t i[N_INTEGER > 0 ? N_INTEGER : 1];
    bool b[N_BOOLEAN > 0 ? N_BOOLEAN : 1];
    for (size_t k = 0; k < model_info.n_variables; k++) {
        const ModelVariable *v = &model_info.variables[k];
        if (v->type == MODEL_REAL) r[v->index] = v->start;
        else if (v->type == MODEL_INTEGER) i[v->index] = (int32_t)v->start;
        else b[v->index] = v->start != 0.0;
    }
    ModelData md = {0.0, r, i, b, NULL};   /* the plant keeps no model memory */
    model_initialize(&md);
    double t0 = now();
    for (long k = 0; k < n; k++) {
        r[model_info.state_index[0]] = 1e-3 * (double)(k & 1023);   /* defeat caching */
        model_evaluate(&md);
        sink += r[model_info.derivative_index[1]];
    }
    double t_floor = (now() - t0) / (double)n;

    /* ---- the FMU through its FMI 2.0 API -------------------------------------------- */
    void *h = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!h) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    LOAD(h, fmi2Instantiate) LOAD(h, fmi2SetupExperiment) LOAD(h, fmi2EnterInitializationMode)
    LOAD(h, fmi2ExitInitializationMode) LOAD(h, fmi2NewDiscreteStates)
    LOAD(h, fmi2EnterContinuousTimeMode) LOAD(h, fmi2SetContinuousStates)
    LOAD(h, fmi2GetDerivatives) LOAD(h, fmi2SetTime) LOAD(h, fmi2DoStep)
    LOAD(h, fmi2FreeInstance) LOAD(h, fmi2Terminate)
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    size_t nx = model_info.n_states;
    double x[16], dx[16];
    fmi2Component c = p_fmi2Instantiate("me", fmi2ModelExchange, model_info.instantiation_token, "", &cb,
                                        fmi2False, fmi2False);
    if (!c) return 3;
    p_fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    p_fmi2EnterInitializationMode(c);
    p_fmi2ExitInitializationMode(c);
    fmi2EventInfo ei;
    memset(&ei, 0, sizeof ei);
    p_fmi2NewDiscreteStates(c, &ei);
    p_fmi2EnterContinuousTimeMode(c);
    for (size_t k = 0; k < nx && k < 16; k++) x[k] = r[model_info.state_index[k]];
    t0 = now();
    for (long k = 0; k < n; k++) {
        x[0] = 1e-3 * (double)(k & 1023);
        p_fmi2SetTime(c, 1e-6 * (double)k);
        p_fmi2SetContinuousStates(c, x, nx);
        p_fmi2GetDerivatives(c, dx, nx);
        sink += dx[1];
    }
    double t_fmu = (now() - t0) / (double)n;
    p_fmi2Terminate(c);
    p_fmi2FreeInstance(c);

    /* ---- a 10 s Co-Simulation run, 1 ms communication steps ------------------------- */
    fmi2Component s = p_fmi2Instantiate("cs", fmi2CoSimulation, model_info.instantiation_token, "", &cb,
                                        fmi2False, fmi2False);
    if (!s) return 3;
    p_fmi2SetupExperiment(s, fmi2False, 0.0, 0.0, fmi2True, 10.0);
    p_fmi2EnterInitializationMode(s);
    p_fmi2ExitInitializationMode(s);
    t0 = now();
    for (int k = 0; k < 10000; k++) {
        if (p_fmi2DoStep(s, 1e-3 * k, 1e-3, fmi2True) != fmi2OK) { fprintf(stderr, "doStep\n"); return 4; }
    }
    double t_cs = now() - t0;
    p_fmi2Terminate(s);
    p_fmi2FreeInstance(s);
    dlclose(h);

    printf("floor_model_evaluate_ns %.2f\n", 1e9 * t_floor);
    printf("fmi2GetDerivatives_ns %.2f\n", 1e9 * t_fmu);
    printf("cs_10s_run_ms %.3f\n", 1e3 * t_cs);
    printf("cs_10s_run_in_floor_calls %.0f\n", t_cs / t_floor);
    printf("sink %g\n", (double)sink);
    return 0;
}
