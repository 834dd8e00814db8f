/* Runs the whole-car S-function (sfun_<lib>_car) as Simulink would, through the stand-in
   simstruc.h: dialog parameters p and x0, then mdlInitializeSizes, mdlInitializeSampleTimes,
   mdlStart, mdlInitializeConditions (prints the initial states), then at a state and input
   read from the file mdlOutputs and mdlDerivatives (prints the outputs, then the derivatives),
   mdlTerminate. The file holds p (NP values), x0 (NX), u (NU), x (NX); with a second argument
   the parameter p is given one value short (the block must refuse it). Prints
   "cont NX in NU feedthrough out NY ts" first. */
#include <stdio.h>
#include "simstruc.h"
#include SFUN_SOURCE

static int read_values(FILE* f, double* a, int n) {
  for (int k = 0; k < n; ++k)
    if (fscanf(f, "%lf", a + k) != 1) return 1;
  return 0;
}

int main(int argc, char** argv) {
  SimStruct S = {0};
  FILE* f = argc > 1 ? fopen(argv[1], "r") : NULL;
  if (!f) return 2;
  mxArray* P = mxCreateDoubleMatrix(argc > 2 ? NP - 1 : NP, 1, mxREAL);
  mxArray* X0 = mxCreateDoubleMatrix(NX, 1, mxREAL);
  double u[NU > 0 ? NU : 1], x[NX], p[NP > 0 ? NP : 1];
  const real_T* uptr[NU > 0 ? NU : 1];
  if (read_values(f, p, NP) || read_values(f, mxGetPr(X0), NX) || read_values(f, u, NU) || read_values(f, x, NX))
    return 2;
  for (size_t k = 0; k < mxGetNumberOfElements(P); ++k) mxGetPr(P)[k] = p[k];
  S.params[0] = P;
  S.params[1] = X0;
  S.n_params = 2;
  mdlInitializeSizes(&S);
  if (S.error) {
    printf("error %s\n", S.error);
    return 4;
  }
  mdlInitializeSampleTimes(&S);
  S.x = (real_T*)calloc(NX, sizeof(real_T));
  S.dx = (real_T*)calloc(NX, sizeof(real_T));
  for (int i = 0; i < NU; ++i) uptr[i] = u + i;
  S.in_ptrs[0] = uptr;
  S.out[0] = (real_T*)calloc(S.out_rows[0] ? S.out_rows[0] : 1, sizeof(real_T));
  mdlStart(&S);
  mdlInitializeConditions(&S);
  printf("cont %d in %d %d out %d %g\n", S.n_cont, S.in_rows[0], S.in_feedthrough[0], S.out_rows[0], S.sample_time);
  for (int i = 0; i < NX; ++i) printf("%.17g\n", S.x[i]);
  for (int i = 0; i < NX; ++i) S.x[i] = x[i];
  mdlOutputs(&S, 0);
  mdlDerivatives(&S);
  if (S.error) {
    printf("error %s\n", S.error);
    return 4;
  }
  for (int i = 0; i < S.out_rows[0]; ++i) printf("%.17g\n", S.out[0][i]);
  for (int i = 0; i < NX; ++i) printf("%.17g\n", S.dx[i]);
  mdlTerminate(&S);
  return 0;
}
