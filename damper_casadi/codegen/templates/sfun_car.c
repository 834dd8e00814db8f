/* sfun_@lib@_car: the whole @model@ car as one Simulink block, written by damper_casadi @version@.

   A level-2 C S-function with continuous states: the car's @nx@ states live inside the block
   and Simulink's own solver integrates them (ode15s, ode23t, ... : the car is stiff with stiff
   dampers, choose an implicit solver), the @nu@ inputs on input port 1, the @ny@ outputs on
   output port 1 (orders and units in manifest.json and example_inputs.mat), direct feedthrough
   (a tyre load follows its road input at once), continuous sample time.

   Dialog parameters (in this order):
     1  p   the @np@ model parameters, in the manifest's parameter_order (SI)
     2  x0  the @nx@ initial states (the manifest's state_order; the example: the static
            equilibrium of the exported values)

   It calls @gen@.c, CasADi's generated right-hand side and outputs of the car with the
   parameters as an input (so a parameter is a dialog value, not a rebuild). Build it with
   build.m (mex with MATLAB's C compiler); car_example.m builds a Simulink model around it. */

#define S_FUNCTION_NAME sfun_@lib@_car
#define S_FUNCTION_LEVEL 2

#include "simstruc.h"
#include "@gen@.h"

#define NX @nx@
#define NU @nu@
#define NY @ny@
#define NP @np@
#define SZ_ARG @sz_arg@
#define SZ_RES @sz_res@
#define SZ_IW @sz_iw@
#define SZ_W @sz_w@

typedef long long int ll;

static int check_param(SimStruct* S, int k, size_t n, const char* what) {
  const mxArray* a = ssGetSFcnParam(S, k);
  if (!mxIsDouble(a) || mxGetNumberOfElements(a) != n) {
    ssSetErrorStatus(S, what);
    return 1;
  }
  return 0;
}

#define MDL_CHECK_PARAMETERS
static void mdlCheckParameters(SimStruct* S) {
  if (check_param(S, 0, NP, "sfun_@lib@_car: parameter 1 (p) must be a real vector of the @np@ model parameters"))
    return;
  check_param(S, 1, NX, "sfun_@lib@_car: parameter 2 (x0) must be a real vector of the @nx@ initial states");
}

static void mdlInitializeSizes(SimStruct* S) {
  ssSetNumSFcnParams(S, 2);
  if (ssGetNumSFcnParams(S) != ssGetSFcnParamsCount(S)) return;
  mdlCheckParameters(S);
  if (ssGetErrorStatus(S) != NULL) return;
  ssSetNumContStates(S, NX);
  ssSetNumDiscStates(S, 0);
  if (!ssSetNumInputPorts(S, 1)) return;
  ssSetInputPortWidth(S, 0, NU);
  ssSetInputPortDirectFeedThrough(S, 0, 1);
  if (!ssSetNumOutputPorts(S, 1)) return;
  ssSetOutputPortWidth(S, 0, NY);
  ssSetNumSampleTimes(S, 1);
  ssSetNumRWork(S, 0);
  ssSetNumIWork(S, 0);
  ssSetNumPWork(S, 4);
  ssSetNumModes(S, 0);
  ssSetNumNonsampledZCs(S, 0);
  ssSetOptions(S, 0);
}

static void mdlInitializeSampleTimes(SimStruct* S) {
  ssSetSampleTime(S, 0, CONTINUOUS_SAMPLE_TIME);
  ssSetOffsetTime(S, 0, 0.0);
}

#define MDL_START
static void mdlStart(SimStruct* S) {
  void** pw = ssGetPWork(S);
  pw[0] = malloc(sizeof(double*) * (SZ_ARG > 3 ? SZ_ARG : 3));
  pw[1] = malloc(sizeof(double*) * (SZ_RES > 1 ? SZ_RES : 1));
  pw[2] = malloc(sizeof(ll) * (SZ_IW > 1 ? SZ_IW : 1));
  pw[3] = malloc(sizeof(double) * ((SZ_W > 1 ? SZ_W : 1) + NU));
  if (!pw[0] || !pw[1] || !pw[2] || !pw[3]) ssSetErrorStatus(S, "sfun_@lib@_car: out of memory");
}

#define MDL_INITIALIZE_CONDITIONS
static void mdlInitializeConditions(SimStruct* S) {
  const double* x0 = mxGetPr(ssGetSFcnParam(S, 1));
  double* x = ssGetContStates(S);
  for (int i = 0; i < NX; ++i) x[i] = x0[i];
}

/* f(x, u, p) -> out: the right-hand side (which = 0) or the outputs (1) */
static int call(SimStruct* S, int which, double* out) {
  void** pw = ssGetPWork(S);
  const double** arg = (const double**)pw[0];
  double** res = (double**)pw[1];
  double* w = (double*)pw[3];
  double* u = w + (SZ_W > 1 ? SZ_W : 1);
  InputRealPtrsType up = ssGetInputPortRealSignalPtrs(S, 0);
  for (int i = 0; i < NU; ++i) u[i] = *up[i];
  arg[0] = ssGetContStates(S);
  arg[1] = u;
  arg[2] = mxGetPr(ssGetSFcnParam(S, 0));
  res[0] = out;
  return which == 0 ? @lib@_car_rhs(arg, res, (ll*)pw[2], w, 0) : @lib@_car_outputs(arg, res, (ll*)pw[2], w, 0);
}

static void mdlOutputs(SimStruct* S, int_T tid) {
  (void)tid;
  if (call(S, 1, ssGetOutputPortRealSignal(S, 0))) ssSetErrorStatus(S, "sfun_@lib@_car: evaluating the outputs failed");
}

#define MDL_DERIVATIVES
static void mdlDerivatives(SimStruct* S) {
  if (call(S, 0, ssGetdX(S))) ssSetErrorStatus(S, "sfun_@lib@_car: evaluating the right-hand side failed");
}

static void mdlTerminate(SimStruct* S) {
  void** pw = ssGetPWork(S);
  for (int i = 0; i < 4; ++i) {
    free(pw[i]);
    pw[i] = NULL;
  }
}

#ifdef MATLAB_MEX_FILE
#include "simulink.c"
#else
#include "cg_sfun.h"
#endif
