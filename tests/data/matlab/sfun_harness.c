/* Runs a generated S-function as Simulink would, through the stand-in simstruc.h:
   mdlInitializeSizes, mdlInitializeSampleTimes, then mdlOutputs on inputs read from a text
   file (per input port: its values column-major, sized as the S-function declared), then
   mdlTerminate; prints "NIN NOUT", each port's "ROWS COLS", then each output's values. */
#include <stdio.h>
#include "simstruc.h"
#include SFUN_SOURCE

int main(int argc, char** argv) {
  SimStruct S = {0};
  FILE* f = argc > 1 ? fopen(argv[1], "r") : NULL;
  if (!f) return 2;
  mdlInitializeSizes(&S);
  mdlInitializeSampleTimes(&S);
  for (int i = 0; i < S.n_in; ++i) {
    int n = S.in_rows[i] * S.in_cols[i];
    real_T* buf = (real_T*)malloc(sizeof(real_T) * (n ? n : 1));
    S.in_ptrs[i] = (const real_T**)malloc(sizeof(real_T*) * (n ? n : 1));
    for (int k = 0; k < n; ++k) {
      if (fscanf(f, "%lf", buf + k) != 1) return 2;
      S.in_ptrs[i][k] = buf + k;
    }
  }
  for (int i = 0; i < S.n_out; ++i) {
    int n = S.out_rows[i] * S.out_cols[i];
    S.out[i] = (real_T*)calloc(n ? n : 1, sizeof(real_T));
  }
  mdlOutputs(&S, 0);
  mdlTerminate(&S);
  printf("%d %d %g\n", S.n_in, S.n_out, S.sample_time);
  for (int i = 0; i < S.n_in; ++i) printf("in %d %d %d\n", S.in_rows[i], S.in_cols[i], S.in_feedthrough[i]);
  for (int i = 0; i < S.n_out; ++i) printf("out %d %d\n", S.out_rows[i], S.out_cols[i]);
  for (int i = 0; i < S.n_out; ++i)
    for (int k = 0; k < S.out_rows[i] * S.out_cols[i]; ++k) printf("%.17g\n", S.out[i][k]);
  return 0;
}
