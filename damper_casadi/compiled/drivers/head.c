
#include <sched.h>
#include <stdlib.h>
#include <string.h>
#include "%(header)s"

typedef long long int ll;

static int work_of(int (*work)(ll*, ll*, ll*, ll*), ll* n) {
  return work(n, n + 1, n + 2, n + 3);
}

/* The work arrays of a generated function's calls (sizes sz from work_of; room for at least
   nargs arguments and nres results): 0 when all were allocated, else 2; work_free frees them. */
typedef struct { const double** arg; double** res; ll* iw; double* w; } work_t;

static int work_alloc(work_t* k, const ll* sz, ll nargs, ll nres) {
  k->arg = (const double**)malloc(sizeof(double*) * (size_t)(sz[0] > nargs ? sz[0] : nargs));
  k->res = (double**)malloc(sizeof(double*) * (size_t)(sz[1] > nres ? sz[1] : nres));
  k->iw = (ll*)malloc(sizeof(ll) * (size_t)(sz[2] > 1 ? sz[2] : 1));
  k->w = (double*)malloc(sizeof(double) * (size_t)(sz[3] > 1 ? sz[3] : 1));
  return k->arg && k->res && k->iw && k->w ? 0 : 2;
}

static void work_free(work_t* k) {
  free(k->arg); free(k->res); free(k->iw); free(k->w);
}

/* In a driver: the work arrays of its generated function's calls, as arg, res, iw, w (walloc
   non-zero when one could not be allocated), from the sizes sz, room for nargs and nres. */
#define DRIVER_WORK(nargs, nres)                                        \
  work_t wk;                                                            \
  const int walloc = work_alloc(&wk, sz, nargs, nres);                  \
  const double** arg = wk.arg;                                          \
  double** res = wk.res;                                                \
  ll* iw = wk.iw;                                                       \
  double* w = wk.w
