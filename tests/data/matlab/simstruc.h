/* A stand-in for Simulink's simstruc.h, for tests only (not MathWorks code): the SimStruct
   calls of CasADi's generated level-2 C S-functions, recorded in a small struct so that a
   harness can size the ports, feed the inputs and read the outputs as Simulink would. It says
   nothing about Simulink's own headers. */
#ifndef __SIMSTRUC__
#define __SIMSTRUC__
#include <stdlib.h>
#include "mex.h" /* the stand-in: mxArray for the dialog parameters */

typedef int int_T;
typedef double real_T;
typedef const real_T* const* InputRealPtrsType;

#define DC_MAX_PORTS 16
typedef struct {
  int_T n_params, n_in, n_out, n_sample_times;
  int_T in_rows[DC_MAX_PORTS], in_cols[DC_MAX_PORTS], in_feedthrough[DC_MAX_PORTS];
  int_T out_rows[DC_MAX_PORTS], out_cols[DC_MAX_PORTS];
  const real_T** in_ptrs[DC_MAX_PORTS];  /* per port: a pointer to each element, as Simulink gives */
  real_T* out[DC_MAX_PORTS];
  double sample_time, offset_time;
  /* a block with continuous states (the whole car): states, their derivatives, pointer work,
     dialog parameters, the error status */
  int_T n_cont, n_pwork;
  real_T *x, *dx;
  void* pwork[8];
  const mxArray* params[4];
  const char* error;
} SimStruct;

#define INHERITED_SAMPLE_TIME (-1.0)
#define CONTINUOUS_SAMPLE_TIME (0.0)
#define FIXED_IN_MINOR_STEP_OFFSET (1.0)
#define MDL_START_AND_MDL_PROCESS_PARAMS_OK 1
#define USE_DEFAULT_SIM_STATE 0

#define ssSetNumSFcnParams(S, n) ((S)->n_params = (n))
#define ssGetNumSFcnParams(S) ((S)->n_params)
#define ssGetSFcnParamsCount(S) ((S)->n_params)
#define ssSetNumNonsampledZCs(S, n) ((void)(n))
#define ssSetNumInputPorts(S, n) ((n) <= DC_MAX_PORTS ? ((S)->n_in = (n), 1) : 0)
#define ssSetNumOutputPorts(S, n) ((n) <= DC_MAX_PORTS ? ((S)->n_out = (n), 1) : 0)
#define ssSetInputPortWidth(S, i, w) ((S)->in_rows[i] = (w), (S)->in_cols[i] = 1)
#define ssSetInputPortMatrixDimensions(S, i, r, c) ((S)->in_rows[i] = (r), (S)->in_cols[i] = (c))
#define ssSetInputPortDirectFeedThrough(S, i, f) ((S)->in_feedthrough[i] = (f))
#define ssSetOutputPortWidth(S, i, w) ((S)->out_rows[i] = (w), (S)->out_cols[i] = 1)
#define ssSetOutputPortMatrixDimensions(S, i, r, c) ((S)->out_rows[i] = (r), (S)->out_cols[i] = (c))
#define ssSetOutputPortOutputExprInRTW(S, i, v) ((void)(i), (void)(v))
#define ssSetModelReferenceNormalModeSupport(S, v) ((void)(v))
#define ssSetNumSampleTimes(S, n) ((S)->n_sample_times = (n))
#define ssSetSimStateCompliance(S, v) ((void)(v))
#define ssSetOptions(S, v) ((void)(v))
#define ssSetSampleTime(S, i, t) ((S)->sample_time = (t))
#define ssSetOffsetTime(S, i, t) ((S)->offset_time = (t))
#define ssGetInputPortRealSignalPtrs(S, i) ((InputRealPtrsType)(S)->in_ptrs[i])
#define ssGetOutputPortRealSignal(S, i) ((S)->out[i])
#define ssGetOutputPortSignal(S, i) ((void*)(S)->out[i])
#define ssSetNumContStates(S, n) ((S)->n_cont = (n))
#define ssSetNumDiscStates(S, n) ((void)(n))
#define ssSetNumRWork(S, n) ((void)(n))
#define ssSetNumIWork(S, n) ((void)(n))
#define ssSetNumModes(S, n) ((void)(n))
#define ssSetNumPWork(S, n) ((S)->n_pwork = (n))
#define ssGetPWork(S) ((S)->pwork)
#define ssGetContStates(S) ((S)->x)
#define ssGetdX(S) ((S)->dx)
#define ssGetSFcnParam(S, i) ((S)->params[i])
#define ssSetErrorStatus(S, m) ((S)->error = (m))
#define ssGetErrorStatus(S) ((S)->error)
#endif
