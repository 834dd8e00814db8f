/* Calls a generated MEX gateway as MATLAB would (mexFunction with the function's name first),
   on matrices read from a text file: a line "NAME NOUT NIN", then per input "ROWS COLS" and its
   values column-major; prints each output as "ROWS COLS" and its values, densified. */
#include "mex.h"
void mexFunction(int resc, mxArray* resv[], int argc, const mxArray* argv[]);

int main(int argc, char** argv) {
  FILE* f = fopen(argv[1], "r");
  char name[256];
  int nout, nin;
  if (!f || fscanf(f, "%255s %d %d", name, &nout, &nin) != 3) return 2;
  const mxArray** in = (const mxArray**)malloc(sizeof(mxArray*) * (nin + 1));
  mxArray** out = (mxArray**)calloc(nout, sizeof(mxArray*));
  in[0] = mxCreateString(name);
  for (int i = 0; i < nin; ++i) {
    size_t m, n;
    if (fscanf(f, "%zu %zu", &m, &n) != 2) return 2;
    mxArray* a = mxCreateDoubleMatrix(m, n, mxREAL);
    for (size_t k = 0; k < m * n; ++k)
      if (fscanf(f, "%lf", a->pr + k) != 1) return 2;
    in[i + 1] = a;
  }
  mexFunction(nout, out, nin + 1, in);
  for (int i = 0; i < nout; ++i) {
    mxArray* a = out[i];
    printf("%zu %zu\n", a->m, a->n);
    for (size_t c = 0; c < a->n; ++c)
      for (size_t r = 0; r < a->m; ++r) {
        double v = 0.0;
        if (!a->is_sparse) v = a->pr[r + a->m * c];
        else
          for (mwIndex k = a->jc[c]; k < a->jc[c + 1]; ++k)
            if (a->ir[k] == r) v = a->pr[k];
        printf("%.17g\n", v);
      }
  }
  return 0;
}
