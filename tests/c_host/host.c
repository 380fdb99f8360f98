/* A minimal non-Python FMI 2.0 host: loads MwipPlant's binary, instantiates it, runs 1 s with u = 0.
 * Usage: host BINARY GUID RESOURCE_URI VR_THETA_B. It needs libpython preloaded (LD_PRELOAD), since
 * pythonfmu's runtime library does not link it: see the README. */
#include <stdio.h>
#include <dlfcn.h>
#include <stdlib.h>
#include <stdarg.h>
typedef void* fmi2Component;
typedef struct { void (*logger)(void*, const char*, int, const char*, const char*, ...); void* (*alloc)(size_t, size_t); void (*freeMemory)(void*); void* stepFinished; void* env; } cb_t;
static void logger(void* env, const char* name, int status, const char* cat, const char* msg, ...) { printf("[%s %d] %s\n", name, status, msg); }
int main(int argc, char** argv) {
  void* h = dlopen(argv[1], RTLD_NOW | RTLD_GLOBAL);
  if (!h) { printf("dlopen: %s\n", dlerror()); return 1; }
  fmi2Component (*inst)(const char*, int, const char*, const char*, const cb_t*, int, int) = dlsym(h, "fmi2Instantiate");
  int (*setup)(fmi2Component, int, double, double, int, double) = dlsym(h, "fmi2SetupExperiment");
  int (*enter)(fmi2Component) = dlsym(h, "fmi2EnterInitializationMode");
  int (*exit_)(fmi2Component) = dlsym(h, "fmi2ExitInitializationMode");
  int (*step)(fmi2Component, double, double, int) = dlsym(h, "fmi2DoStep");
  int (*getr)(fmi2Component, const unsigned*, size_t, double*) = dlsym(h, "fmi2GetReal");
  cb_t cb = { logger, calloc, free, 0, 0 };
  fmi2Component c = inst("plant", 1, argv[2], argv[3], &cb, 0, 1);
  if (!c) { printf("instantiate failed\n"); return 1; }
  setup(c, 0, 0.0, 0, 0, 0.0); enter(c); exit_(c);
  for (int k = 0; k < 1000; k++) step(c, k * 1e-3, 1e-3, 1);
  unsigned vr[1] = { atoi(argv[4]) }; double v[1];
  getr(c, vr, 1, v); printf("theta_b(1 s) = %.9f\n", v[0]);
  return 0;
}
