/* @model@: an FMI 2.0 FMU for Model Exchange and Co-Simulation, written by damper_casadi @version@.

   The model's functions are CasADi's generated C in @gen@.c (the right-hand side, the outputs
   and the @integrator@ step); this file is the FMI 2.0 interface around them. States, inputs,
   outputs and parameters are the modelDescription.xml's, in its value-reference order:
     states x          vr 0 .. @nx_last@
     derivatives xdot  vr @nx@ .. @der_last@
     inputs u          vr @u_first@ .. @u_last@
     outputs y         vr @y_first@ .. @y_last@
     parameters p      vr @p_first@ .. @p_last@   (tunable)
     fmu.step_size     vr @hvr@           (Co-Simulation: the longest internal step [s])
   Model Exchange: the importer integrates xdot = f(x, u, p). Co-Simulation: fmi2DoStep takes
   steps of at most fmu.step_size of @integrator@, the input held over the communication step;
   an implicit step's Newton iterations are repeated until its stage residual is below @stage_tol@
   (at most @maxit@ more), as damper_casadi's own fits and simulations converge them; a step left
   above @stage_fail@ is an error, never a result. */

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "@gen@.h"

/* --- FMI 2.0 types (the standard's fmi2TypesPlatform.h and fmi2FunctionTypes.h, 2-clause BSD,
   Modelica Association Project FMI) --------------------------------------------------------- */
typedef void* fmi2Component;
typedef void* fmi2ComponentEnvironment;
typedef void* fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char* fmi2String;
typedef char fmi2Byte;
#define fmi2True 1
#define fmi2False 0
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef void* (*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void*);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);
typedef struct {
  fmi2CallbackLogger logger;
  fmi2CallbackAllocateMemory allocateMemory;
  fmi2CallbackFreeMemory freeMemory;
  fmi2StepFinished stepFinished;
  fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;
typedef struct {
  fmi2Boolean newDiscreteStatesNeeded;
  fmi2Boolean terminateSimulation;
  fmi2Boolean nominalsOfContinuousStatesChanged;
  fmi2Boolean valuesOfContinuousStatesChanged;
  fmi2Boolean nextEventTimeDefined;
  fmi2Real nextEventTime;
} fmi2EventInfo;

#define EXPORT __attribute__((visibility("default")))
#define NX @nx@
#define NU @nu@
#define NY @ny@
#define NP @np@
#define NZ @nz@
#define VR_DER @nx@
#define VR_U @u_first@
#define VR_Y @y_first@
#define VR_P @p_first@
#define VR_H @hvr@
#define IMPLICIT @implicit@
#define STAGE_TOL @stage_tol@
#define STAGE_FAIL @stage_fail@
#define MAXIT @maxit@

typedef long long int ll;

static const double X_START[NX > 0 ? NX : 1] = {@x_start@};
static const double P_START[NP > 0 ? NP : 1] = {@p_start@};
static const double H_START = @h_start@;

typedef struct {
  fmi2CallbackFunctions cb;
  char name[256];
  fmi2Type type;
  double time, h;
  double x[NX], u[NU > 0 ? NU : 1], p[NP > 0 ? NP : 1];
  double xdot[NX], y[NY > 0 ? NY : 1];
  double z[NZ > 0 ? NZ : 1], znew[NZ > 0 ? NZ : 1];
  int fresh;  /* xdot and y are of the current x, u, p */
  const double** arg;
  double** res;
  ll* iw;
  double* w;
  double worst_residual;
} Instance;

static void say(Instance* m, fmi2Status status, const char* category, const char* message) {
  if (m && m->cb.logger) m->cb.logger(m->cb.componentEnvironment, m->name, status, category, message);
}

typedef int (*work_fn)(ll*, ll*, ll*, ll*);

static void grow(ll* top, work_fn f) {
  ll n[4];
  f(n, n + 1, n + 2, n + 3);
  for (int i = 0; i < 4; ++i) if (n[i] > top[i]) top[i] = n[i];
}

static int evaluate(Instance* m) {
  if (m->fresh) return 0;
  m->arg[0] = m->x; m->arg[1] = m->u; m->arg[2] = m->p;
  m->res[0] = m->xdot;
  if (@prefix@rhs(m->arg, m->res, m->iw, m->w, 0)) return 1;
  m->arg[0] = m->x; m->arg[1] = m->u; m->arg[2] = m->p;
  m->res[0] = m->y;
  if (NY > 0 && @prefix@outputs(m->arg, m->res, m->iw, m->w, 0)) return 1;
  for (int i = 0; i < NX; ++i) if (!isfinite(m->xdot[i])) return 2;
  m->fresh = 1;
  return 0;
}

/* one step of h from m->x with the inputs held: 0, or 1 (the stage residual stays above
   STAGE_FAIL), 2 (a non-finite state) */
static int step(Instance* m, double h) {
  double r = 0.0;
#if IMPLICIT
  m->arg[0] = m->x; m->arg[1] = m->u; m->arg[2] = m->p; m->arg[3] = &h;
  m->res[0] = m->z; m->res[1] = &r;
  if (@prefix@stage0(m->arg, m->res, m->iw, m->w, 0)) return 2;
  for (int it = 0; it < MAXIT && !(r <= STAGE_TOL) && r == r; ++it) {
    m->arg[0] = m->x; m->arg[1] = m->u; m->arg[2] = m->p; m->arg[3] = &h; m->arg[4] = m->z;
    m->res[0] = m->znew; m->res[1] = &r;
    if (@prefix@newton(m->arg, m->res, m->iw, m->w, 0)) return 2;
    memcpy(m->z, m->znew, sizeof(double) * NZ);
  }
  if (!(r <= STAGE_FAIL)) return 1;
  if (r > m->worst_residual) m->worst_residual = r;
  for (int i = 0; i < NX; ++i) m->x[i] += m->z[NX + i];  /* stiffly accurate: x + Z_2 */
#else
  double xn[NX];
  m->arg[0] = m->x; m->arg[1] = m->u; m->arg[2] = m->p; m->arg[3] = &h;
  m->res[0] = xn;
  if (@prefix@step(m->arg, m->res, m->iw, m->w, 0)) return 2;
  memcpy(m->x, xn, sizeof(double) * NX);
  (void)r;
#endif
  for (int i = 0; i < NX; ++i) if (!isfinite(m->x[i])) return 2;
  m->fresh = 0;
  return 0;
}

/* --- common functions --------------------------------------------------------------------- */

EXPORT const char* fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char* fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String cats[]) {
  (void)c; (void)loggingOn; (void)n; (void)cats;
  return fmi2OK;
}

static void reset_values(Instance* m) {
  memcpy(m->x, X_START, sizeof(double) * NX);
  if (NP > 0) memcpy(m->p, P_START, sizeof(double) * NP);
  for (int i = 0; i < NU; ++i) m->u[i] = 0.0;
  m->h = H_START;
  m->time = 0.0;
  m->fresh = 0;
  m->worst_residual = 0.0;
}

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                                     fmi2String resources, const fmi2CallbackFunctions* functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn) {
  (void)resources; (void)visible; (void)loggingOn;
  if (!guid || strcmp(guid, "@guid@") != 0) {
    if (functions && functions->logger)
      functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                        "fmi2Instantiate: the GUID is not this FMU's (@guid@)");
    return NULL;
  }
  Instance* m = (Instance*)calloc(1, sizeof(Instance));
  if (!m) return NULL;
  if (functions) m->cb = *functions;
  snprintf(m->name, sizeof m->name, "%s", instanceName ? instanceName : "@model@");
  m->type = fmuType;
  ll top[4] = {5, 2, 1, 1};
  @work_calls@
  m->arg = (const double**)malloc(sizeof(double*) * (size_t)top[0]);
  m->res = (double**)malloc(sizeof(double*) * (size_t)top[1]);
  m->iw = (ll*)malloc(sizeof(ll) * (size_t)top[2]);
  m->w = (double*)malloc(sizeof(double) * (size_t)top[3]);
  if (!m->arg || !m->res || !m->iw || !m->w) {
    free(m->arg); free(m->res); free(m->iw); free(m->w); free(m);
    return NULL;
  }
  reset_values(m);
  return m;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
  Instance* m = (Instance*)c;
  if (!m) return;
  free(m->arg); free(m->res); free(m->iw); free(m->w); free(m);
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                                      fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
  (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
  ((Instance*)c)->time = startTime;
  return fmi2OK;
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
EXPORT fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
EXPORT fmi2Status fmi2Reset(fmi2Component c) { reset_values((Instance*)c); return fmi2OK; }

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
  Instance* m = (Instance*)c;
  for (size_t i = 0; i < nvr; ++i) {
    unsigned int r = vr[i];
    if (r < VR_DER) { value[i] = m->x[r]; continue; }
    if (r == VR_H) { value[i] = m->h; continue; }
    if (r >= VR_U && r < VR_Y) { value[i] = m->u[r - VR_U]; continue; }
    if (r >= VR_P && r < VR_H) { value[i] = m->p[r - VR_P]; continue; }
    int e = evaluate(m);
    if (e) {
      say(m, fmi2Error, "logStatusError", e == 2 ? "the state derivative is not finite at this state"
                                                 : "evaluating the model failed");
      return fmi2Error;
    }
    if (r < VR_U) value[i] = m->xdot[r - VR_DER];
    else if (r < VR_P) value[i] = m->y[r - VR_Y];
    else { say(m, fmi2Error, "logStatusError", "fmi2GetReal: unknown value reference"); return fmi2Error; }
  }
  return fmi2OK;
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
  Instance* m = (Instance*)c;
  for (size_t i = 0; i < nvr; ++i) {
    unsigned int r = vr[i];
    if (r < VR_DER) m->x[r] = value[i];
    else if (r >= VR_U && r < VR_Y) m->u[r - VR_U] = value[i];
    else if (r >= VR_P && r < VR_H) m->p[r - VR_P] = value[i];
    else if (r == VR_H) {
      if (!(value[i] > 0.0)) { say(m, fmi2Error, "logStatusError", "fmu.step_size must be positive"); return fmi2Error; }
      m->h = value[i];
    } else {
      say(m, fmi2Error, "logStatusError", "fmi2SetReal: this variable cannot be set (an output or a derivative)");
      return fmi2Error;
    }
  }
  m->fresh = 0;
  return fmi2OK;
}

static fmi2Status none_of_that(fmi2Component c, const char* what) {
  say((Instance*)c, fmi2Error, "logStatusError", what);
  return fmi2Error;
}

EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer v[]) {
  (void)vr; (void)v; return nvr ? none_of_that(c, "this FMU has no Integer variables") : fmi2OK;
}
EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean v[]) {
  (void)vr; (void)v; return nvr ? none_of_that(c, "this FMU has no Boolean variables") : fmi2OK;
}
EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String v[]) {
  (void)vr; (void)v; return nvr ? none_of_that(c, "this FMU has no String variables") : fmi2OK;
}
EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer v[]) {
  (void)vr; (void)v; return nvr ? none_of_that(c, "this FMU has no Integer variables") : fmi2OK;
}
EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean v[]) {
  (void)vr; (void)v; return nvr ? none_of_that(c, "this FMU has no Boolean variables") : fmi2OK;
}
EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String v[]) {
  (void)vr; (void)v; return nvr ? none_of_that(c, "this FMU has no String variables") : fmi2OK;
}

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* s) {
  (void)s; return none_of_that(c, "canGetAndSetFMUstate is false");
}
EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
  (void)s; return none_of_that(c, "canGetAndSetFMUstate is false");
}
EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* s) {
  (void)s; return none_of_that(c, "canGetAndSetFMUstate is false");
}
EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t* n) {
  (void)s; (void)n; return none_of_that(c, "canSerializeFMUstate is false");
}
EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
  (void)s; (void)b; (void)n; return none_of_that(c, "canSerializeFMUstate is false");
}
EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate* s) {
  (void)s; (void)b; (void)n; return none_of_that(c, "canSerializeFMUstate is false");
}
EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                               const fmi2ValueReference k[], size_t nk, const fmi2Real dk[],
                                               fmi2Real du[]) {
  (void)u; (void)nu; (void)k; (void)nk; (void)dk; (void)du;
  return none_of_that(c, "providesDirectionalDerivative is false");
}

/* --- Model Exchange ------------------------------------------------------------------------- */

EXPORT fmi2Status fmi2EnterEventMode(fmi2Component c) { (void)c; return fmi2OK; }

EXPORT fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo* info) {
  (void)c;
  info->newDiscreteStatesNeeded = fmi2False;
  info->terminateSimulation = fmi2False;
  info->nominalsOfContinuousStatesChanged = fmi2False;
  info->valuesOfContinuousStatesChanged = fmi2False;
  info->nextEventTimeDefined = fmi2False;
  info->nextEventTime = 0.0;
  return fmi2OK;
}

EXPORT fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { (void)c; return fmi2OK; }

EXPORT fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetPrior, fmi2Boolean* enterEventMode,
                                              fmi2Boolean* terminateSimulation) {
  (void)c; (void)noSetPrior;
  *enterEventMode = fmi2False;
  *terminateSimulation = fmi2False;
  return fmi2OK;
}

EXPORT fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
  ((Instance*)c)->time = time;
  return fmi2OK;
}

EXPORT fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
  Instance* m = (Instance*)c;
  if (nx != NX) return none_of_that(c, "fmi2SetContinuousStates: wrong number of states");
  memcpy(m->x, x, sizeof(double) * NX);
  m->fresh = 0;
  return fmi2OK;
}

EXPORT fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real d[], size_t nx) {
  Instance* m = (Instance*)c;
  if (nx != NX) return none_of_that(c, "fmi2GetDerivatives: wrong number of states");
  int e = evaluate(m);
  if (e) return none_of_that(c, e == 2 ? "the state derivative is not finite at this state" : "evaluating the model failed");
  memcpy(d, m->xdot, sizeof(double) * NX);
  return fmi2OK;
}

EXPORT fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t ni) {
  (void)z; return ni ? none_of_that(c, "this FMU has no event indicators") : fmi2OK;
}

EXPORT fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
  Instance* m = (Instance*)c;
  if (nx != NX) return none_of_that(c, "fmi2GetContinuousStates: wrong number of states");
  memcpy(x, m->x, sizeof(double) * NX);
  return fmi2OK;
}

EXPORT fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
  (void)c;
  for (size_t i = 0; i < nx; ++i) x[i] = 1.0;
  return fmi2OK;
}

/* --- Co-Simulation --------------------------------------------------------------------------- */

EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                              const fmi2Integer order[], const fmi2Real value[]) {
  (void)vr; (void)order; (void)value;
  return nvr ? none_of_that(c, "canInterpolateInputs is false") : fmi2OK;
}

EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                               const fmi2Integer order[], fmi2Real value[]) {
  (void)vr; (void)order; (void)value;
  return nvr ? none_of_that(c, "maxOutputDerivativeOrder is 0") : fmi2OK;
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real H, fmi2Boolean noSetPrior) {
  Instance* m = (Instance*)c;
  (void)noSetPrior;
  if (!(H >= 0.0)) return none_of_that(c, "fmi2DoStep: a negative communication step");
  if (H == 0.0) return fmi2OK;
  long n = (long)ceil(H / m->h - 1e-9);
  if (n < 1) n = 1;
  double hs = H / (double)n;
  for (long k = 0; k < n; ++k) {
    int e = step(m, hs);
    if (e) {
      char msg[256];
      if (e == 1)
        snprintf(msg, sizeof msg, "the @integrator@ step at t = %.6g s does not converge (stage residual above %g)",
                 t + (double)k * hs, STAGE_FAIL);
      else
        snprintf(msg, sizeof msg, "the state is not finite after the @integrator@ step at t = %.6g s",
                 t + (double)k * hs);
      say(m, fmi2Error, "logStatusError", msg);
      return fmi2Error;
    }
  }
  m->time = t + H;
  return fmi2OK;
}

EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2OK; }

EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status* v) {
  (void)c; (void)s; *v = fmi2OK; return fmi2OK;
}
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real* v) {
  if (s == fmi2LastSuccessfulTime) { *v = ((Instance*)c)->time; return fmi2OK; }
  return fmi2Discard;
}
EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer* v) {
  (void)c; (void)s; (void)v; return fmi2Discard;
}
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean* v) {
  if (s == fmi2Terminated) { (void)c; *v = fmi2False; return fmi2OK; }
  return fmi2Discard;
}
EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String* v) {
  (void)c; (void)s; (void)v; return fmi2Discard;
}
