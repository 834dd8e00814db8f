/* A stand-in for MATLAB's mex.h, for tests only (not MathWorks code): the part of the MEX API
   that CasADi's generated gateway calls, on dense or sparse double matrices and char arrays.
   It lets the gateway be compiled and run without MATLAB; it says nothing about MATLAB's own
   headers. */
#ifndef DC_STUB_MEX_H
#define DC_STUB_MEX_H
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef size_t mwSize;
typedef size_t mwIndex;
typedef enum { mxREAL = 0 } mxComplexity;
typedef struct mxArray_tag {
  int is_char, is_sparse;
  size_t m, n, nzmax;
  double* pr;
  mwIndex *ir, *jc;
  char* str;
} mxArray;

static mxArray* mxCreateDoubleMatrix(size_t m, size_t n, mxComplexity c) {
  mxArray* a = (mxArray*)calloc(1, sizeof(mxArray));
  (void)c;
  a->m = m; a->n = n;
  a->pr = (double*)calloc(m * n ? m * n : 1, sizeof(double));
  return a;
}
static mxArray* mxCreateSparse(size_t m, size_t n, size_t nzmax, mxComplexity c) {
  mxArray* a = (mxArray*)calloc(1, sizeof(mxArray));
  (void)c;
  a->m = m; a->n = n; a->nzmax = nzmax; a->is_sparse = 1;
  a->pr = (double*)calloc(nzmax ? nzmax : 1, sizeof(double));
  a->ir = (mwIndex*)calloc(nzmax ? nzmax : 1, sizeof(mwIndex));
  a->jc = (mwIndex*)calloc(n + 1, sizeof(mwIndex));
  return a;
}
static mxArray* mxCreateString(const char* s) {
  mxArray* a = (mxArray*)calloc(1, sizeof(mxArray));
  a->is_char = 1; a->m = 1; a->n = strlen(s);
  a->str = (char*)malloc(a->n + 1);
  memcpy(a->str, s, a->n + 1);
  return a;
}
static int mxGetString(const mxArray* a, char* buf, mwSize len) {
  if (!a->is_char || len == 0) return 1;
  strncpy(buf, a->str, len - 1);
  buf[len - 1] = 0;
  return strlen(a->str) >= len ? 1 : 0;  /* MATLAB: nonzero when truncated */
}
static int mxIsDouble(const mxArray* a) { return !a->is_char; }
static int mxIsSparse(const mxArray* a) { return a->is_sparse; }
static mwSize mxGetNumberOfDimensions(const mxArray* a) { (void)a; return 2; }
static size_t mxGetM(const mxArray* a) { return a->m; }
static size_t mxGetNumberOfElements(const mxArray* a) { return a->m * a->n; }
static size_t mxGetN(const mxArray* a) { return a->n; }
static void* mxGetData(const mxArray* a) { return a->pr; }
static double* mxGetPr(const mxArray* a) { return a->pr; }
static mwIndex* mxGetIr(const mxArray* a) { return a->ir; }
static mwIndex* mxGetJc(const mxArray* a) { return a->jc; }
static void mexErrMsgTxt(const char* t) { fprintf(stderr, "mex error: %s\n", t); exit(3); }
static void mexErrMsgIdAndTxt(const char* id, const char* fmt, ...) {
  va_list ap;
  fprintf(stderr, "mex error %s: ", id);
  va_start(ap, fmt); vfprintf(stderr, fmt, ap); va_end(ap);
  fprintf(stderr, "\n");
  exit(3);
}
#endif
