/* The topology search's screen, one evaluation of the covariance by blocks in C: the arithmetic
 * of damper_casadi/studies/screen_blocks.py (BlockCovariance.solve), line for line, with LAPACK's
 * dgees and BLAS's dgemm called through the pointers SciPy exports (scipy.linalg.cython_lapack /
 * cython_blas, given once to dc_screen_init) and the triangular Sylvester equations solved here
 * (LAPACK's dtrsyl calls a BLAS dot product for each entry: most of its time on 17 x 16). What it
 * saves is NumPy's overhead of some sixty calls on matrices of 16-34 rows and dtrsyl's.
 *
 * Every matrix is column-major. The layout L (64-bit integers):
 *   L[0] nx (car states), L[1] nr (road states), L[2] nm (measured rows), L[3] ng (noise inputs),
 *   L[4] parts (1 or 2), L[5] check (1: return 2 where A couples the halves),
 *   L[6] Zc (nx x nx, or 0 for the identity), L[7] Rf (nr x nr), L[8] P22t (nr x nr),
 *   L[9] G2t (nr x ng), then for each part p, at 10 + 5 p: c0, cn (its car states), r0, rn (its
 *   road states) and S_p (rn x rn, the road's Schur form of that half).
 * D: W (the noise intensity), the mirror's tolerance, the stability margin.
 * solve_blocks' out: J, then W1 (nx x nx), W2 (nx x nr), Y1 (nm x nx), Y2 (nm x nr) (what
 * dc_screen_evaluate takes back through the road offset).
 * work: dc_screen_work(...) doubles; iwork: 3 nx + 2 max(nx, nr) ints.
 * Returns 0, 1 (not stable: J is infinite) or 2 (the halves are coupled: solve the whole). */
#include <math.h>
#include <string.h>

typedef int (*dc_select)(double *, double *);
typedef void (*dc_dgees)(char *, char *, dc_select, int *, double *, int *, int *, double *, double *,
                         double *, int *, double *, int *, int *, int *);
typedef void (*dc_dgemm)(char *, char *, int *, int *, int *, double *, double *, int *, double *, int *,
                         double *, double *, int *);

static dc_dgees p_dgees = 0;
static dc_dgemm p_dgemm = 0;

int dc_screen_init(void *dgees, void *dgemm) {
  p_dgees = (dc_dgees)dgees;
  p_dgemm = (dc_dgemm)dgemm;
  return (p_dgees && p_dgemm) ? 0 : -1;
}

static int no_select(double *re, double *im) {
  (void)re;
  (void)im;
  return 0;
}

/* C = alpha op(A) op(B) + beta C, op(A) m x k, op(B) k x n */
static void mm(char ta, char tb, int m, int n, int k, double alpha, const double *A, int lda, const double *B,
               int ldb, double beta, double *C, int ldc) {
  if (m <= 0 || n <= 0) return;
  if (lda < 1) lda = 1;
  if (ldb < 1) ldb = 1;
  if (ldc < 1) ldc = 1;
  p_dgemm(&ta, &tb, &m, &n, &k, &alpha, (double *)A, &lda, (double *)B, &ldb, &beta, C, &ldc);
}

static void get_block(const double *X, int ld, int r0, int c0, int m, int n, double *Y) {
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < m; ++i) Y[i + (size_t)j * m] = X[r0 + i + (size_t)(c0 + j) * ld];
}

static void put_block(double *X, int ld, int r0, int c0, int m, int n, const double *Y) {
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < m; ++i) X[r0 + i + (size_t)(c0 + j) * ld] = Y[i + (size_t)j * m];
}

static void symmetrise(double *X, int n) {
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < j; ++i) {
      double v = 0.5 * (X[i + (size_t)j * n] + X[j + (size_t)i * n]);
      X[i + (size_t)j * n] = v;
      X[j + (size_t)i * n] = v;
    }
}

/* x (k unknowns, k <= 4) solving M x = b (M k x k, column-major; both overwritten): Gaussian
 * elimination with partial pivoting, a zero pivot replaced by a tiny one as LAPACK's dlasy2 does */
static void small_solve(double *M, double *b, int k) {
  double big = 0.0;
  for (int i = 0; i < k * k; ++i) big = fmax(big, fabs(M[i]));
  const double smin = fmax(2.220446049250313e-16 * big, 2.2250738585072014e-308);
  for (int c = 0; c < k; ++c) {
    int piv = c;
    for (int r = c + 1; r < k; ++r)
      if (fabs(M[r + c * k]) > fabs(M[piv + c * k])) piv = r;
    if (piv != c) {
      for (int j = 0; j < k; ++j) {
        double t = M[c + j * k];
        M[c + j * k] = M[piv + j * k];
        M[piv + j * k] = t;
      }
      double t = b[c];
      b[c] = b[piv];
      b[piv] = t;
    }
    if (fabs(M[c + c * k]) < smin) M[c + c * k] = smin;
    for (int r = c + 1; r < k; ++r) {
      double f = M[r + c * k] / M[c + c * k];
      for (int j = c; j < k; ++j) M[r + j * k] -= f * M[c + j * k];
      b[r] -= f * b[c];
    }
  }
  for (int c = k - 1; c >= 0; --c) {
    double v = b[c];
    for (int j = c + 1; j < k; ++j) v -= M[c + j * k] * b[j];
    b[c] = v / M[c + c * k];
  }
}

/* the diagonal blocks of a real Schur form T (n x n): start[i] and size[i] (1 or 2) of each */
static int schur_blocks(const double *T, int n, int *start, int *size) {
  int nb = 0;
  for (int i = 0; i < n;) {
    int s = (i + 1 < n && T[i + 1 + (size_t)i * n] != 0.0) ? 2 : 1;
    start[nb] = i;
    size[nb++] = s;
    i += s;
  }
  return nb;
}

/* X (in place of R, m x n, leading dimension ld) with T1 X + X T2^T = R (adjoint: T1^T X + X T2 =
 * R), T1 (m x m) and T2 (n x n) real Schur forms: Bartels-Stewart by the 1x1 and 2x2 blocks of
 * each, every solved block's part taken out of the equations still to solve (what LAPACK's
 * dtrsyl does, without its call of a BLAS dot product for every entry) */
static void sylvester(const double *T1, int m, const double *T2, int n, double *R, int ld, int adjoint,
                      int *iw) {
  int *s1 = iw, *z1 = iw + m, *s2 = iw + 2 * m, *z2 = iw + 2 * m + n;
  const int b1 = schur_blocks(T1, m, s1, z1), b2 = schur_blocks(T2, n, s2, z2);
  double M[16], x[4];
  for (int lb = 0; lb < b2; ++lb) {
    const int l = adjoint ? lb : b2 - 1 - lb, c0 = s2[l], q = z2[l];
    for (int kb = 0; kb < b1; ++kb) {
      const int k = adjoint ? kb : b1 - 1 - kb, r0 = s1[k], p = z1[k], pq = p * q;
      for (int i = 0; i < pq * pq; ++i) M[i] = 0.0;
      for (int j = 0; j < q; ++j)
        for (int i = 0; i < p; ++i) {
          const int e = i + j * p;
          x[e] = R[r0 + i + (size_t)(c0 + j) * ld];
          for (int a = 0; a < p; ++a)   /* T1 X (adjoint: T1^T X) */
            M[e + (a + j * p) * pq] += adjoint ? T1[r0 + a + (size_t)(r0 + i) * m] : T1[r0 + i + (size_t)(r0 + a) * m];
          for (int b = 0; b < q; ++b)   /* X T2^T (adjoint: X T2) */
            M[e + (i + b * p) * pq] += adjoint ? T2[c0 + b + (size_t)(c0 + j) * n] : T2[c0 + j + (size_t)(c0 + b) * n];
        }
      small_solve(M, x, pq);
      for (int j = 0; j < q; ++j)
        for (int i = 0; i < p; ++i) {
          const double v = x[i + j * p];
          const int row = r0 + i, col = c0 + j;
          R[row + (size_t)col * ld] = v;
          if (!adjoint) {
            for (int r = 0; r < r0; ++r) R[r + (size_t)col * ld] -= T1[r + (size_t)row * m] * v;
            for (int c = 0; c < c0; ++c) R[row + (size_t)c * ld] -= v * T2[c + (size_t)col * n];
          } else {
            for (int r = r0 + p; r < m; ++r) R[r + (size_t)col * ld] -= T1[row + (size_t)r * m] * v;
            for (int c = c0 + q; c < n; ++c) R[row + (size_t)c * ld] -= v * T2[col + (size_t)c * n];
          }
        }
    }
  }
}

/* X (its block at r0, c0 of m x n) = the solution of T1 X + X T2^T = R (adjoint: T1^T X + X T2 = R),
 * R taken from the same block of Rfull; buf holds m x n */
static void trsyl_block(const double *T1, int m, const double *T2, int n, const double *Rfull, int ld, int r0,
                        int c0, int adjoint, double *Xfull, double *buf, int *iw) {
  if (m <= 0 || n <= 0) return;
  get_block(Rfull, ld, r0, c0, m, n, buf);
  sylvester(T1, m, T2, n, buf, m, adjoint, iw);
  put_block(Xfull, ld, r0, c0, m, n, buf);
}

static int solve_blocks(const long long *L, const double *D, const double *A, const double *E, const double *G1,
                        const double *C1, const double *C2, int gradient, double *out, double *work, int *iwork) {
  const int nx = (int)L[0], nr = (int)L[1], nm = (int)L[2], ng = (int)L[3], parts = (int)L[4];
  const int check = (int)L[5];
  const double *Zc = (const double *)(size_t)L[6], *Rf = (const double *)(size_t)L[7];
  const double *P22t = (const double *)(size_t)L[8], *G2t = (const double *)(size_t)L[9];
  const double W = D[0], tol = D[1], margin = D[2];
  int c0[2], cn[2], r0[2], rn[2];
  const double *S[2];
  double *T[2], *U[2];
  double *w = work;
  const size_t xx = (size_t)nx * nx, xr = (size_t)nx * nr;
  for (int p = 0; p < parts; ++p) {
    c0[p] = (int)L[10 + 5 * p];
    cn[p] = (int)L[11 + 5 * p];
    r0[p] = (int)L[12 + 5 * p];
    rn[p] = (int)L[13 + 5 * p];
    S[p] = (const double *)(size_t)L[14 + 5 * p];
  }
  /* the state matrix in the halves' basis, and the mirror's check */
  double *At = w;
  w += xx;
  double *tmp = w;
  w += (size_t)nx * (nx > nr ? nx : nr);
  if (Zc) {
    mm('T', 'N', nx, nx, nx, 1.0, Zc, nx, A, nx, 0.0, tmp, nx);
    mm('N', 'N', nx, nx, nx, 1.0, tmp, nx, Zc, nx, 0.0, At, nx);
  } else {
    memcpy(At, A, xx * sizeof(double));
  }
  if (check && parts == 2) {
    double scale = 0.0, off = 0.0;
    for (size_t i = 0; i < xx; ++i) scale = fmax(scale, fabs(At[i]));
    for (int j = 0; j < cn[1]; ++j)
      for (int i = 0; i < cn[0]; ++i) {
        off = fmax(off, fabs(At[c0[0] + i + (size_t)(c0[1] + j) * nx]));
        off = fmax(off, fabs(At[c0[1] + j + (size_t)(c0[0] + i) * nx]));
      }
    if (off > tol * scale) return 2;
  }
  /* each half's real Schur form */
  double maxre = -INFINITY, maxabs = 0.0;
  for (int p = 0; p < parts; ++p) {
    int n = cn[p], lda = n > 0 ? n : 1, sdim = 0, info = 0, lwork = 8 * (n > 1 ? n : 1);
    char jobvs = 'V', sort = 'N';
    T[p] = w;
    w += (size_t)n * n;
    U[p] = w;
    w += (size_t)n * n;
    double *wr = w, *wi = w + n, *dw = w + 2 * n;
    get_block(At, nx, c0[p], c0[p], n, n, T[p]);
    if (n > 0) {
      p_dgees(&jobvs, &sort, no_select, &n, T[p], &lda, &sdim, wr, wi, U[p], &lda, dw, &lwork, iwork, &info);
      if (info != 0) return 1;
    }
    for (int i = 0; i < n; ++i) {
      maxre = fmax(maxre, wr[i]);
      maxabs = fmax(maxabs, hypot(wr[i], wi[i]));
    }
  }
  if (!(maxre < -margin * fmax(1.0, maxabs))) return 1;
  /* Lf = Zc diag(U_p) */
  double *Lf = w;
  w += xx;
  memset(Lf, 0, xx * sizeof(double));
  for (int p = 0; p < parts; ++p) {
    if (Zc)
      mm('N', 'N', nx, cn[p], cn[p], 1.0, Zc + (size_t)c0[p] * nx, nx, U[p], cn[p], 0.0, Lf + (size_t)c0[p] * nx,
         nx);
    else
      put_block(Lf, nx, c0[p], c0[p], cn[p], cn[p], U[p]);
  }
  double *Et = w; w += xr;
  double *G1t = w; w += (size_t)nx * ng;
  double *C1t = w; w += (size_t)nm * nx;
  double *C2t = w; w += (size_t)nm * nr;
  double *R12 = w; w += xr;
  double *Y12 = w; w += xr;
  double *EY = w; w += xx;
  double *R11 = w; w += xx;
  double *Y11 = w; w += xx;
  double *H1 = w; w += (size_t)nm * nx;
  double *H2 = w; w += (size_t)nm * nr;
  double *buf = w; w += xr > xx ? xr : xx;
  mm('T', 'N', nx, nr, nx, 1.0, Lf, nx, E, nx, 0.0, tmp, nx);
  mm('N', 'N', nx, nr, nr, 1.0, tmp, nx, Rf, nr, 0.0, Et, nx);
  mm('T', 'N', nx, ng, nx, 1.0, Lf, nx, G1, nx, 0.0, G1t, nx);
  mm('N', 'N', nm, nx, nx, 1.0, C1, nm, Lf, nx, 0.0, C1t, nm);
  mm('N', 'N', nm, nr, nr, 1.0, C2, nm, Rf, nr, 0.0, C2t, nm);
  /* the covariance's blocks: Y12, then Y11 */
  mm('N', 'T', nx, nr, ng, -W, G1t, nx, G2t, nr, 0.0, R12, nx);
  mm('N', 'N', nx, nr, nr, -1.0, Et, nx, P22t, nr, 1.0, R12, nx);
  memset(Y12, 0, xr * sizeof(double));
  for (int p = 0; p < parts; ++p)
    trsyl_block(T[p], cn[p], S[p], rn[p], R12, nx, c0[p], r0[p], 0, Y12, buf, iwork + nx);
  mm('N', 'T', nx, nx, nr, 1.0, Et, nx, Y12, nx, 0.0, EY, nx);
  mm('N', 'T', nx, nx, ng, -W, G1t, nx, G1t, nx, 0.0, R11, nx);
  for (int j = 0; j < nx; ++j)
    for (int i = 0; i < nx; ++i) R11[i + (size_t)j * nx] -= EY[i + (size_t)j * nx] + EY[j + (size_t)i * nx];
  memset(Y11, 0, xx * sizeof(double));
  for (int p = 0; p < parts; ++p)
    trsyl_block(T[p], cn[p], T[p], cn[p], R11, nx, c0[p], c0[p], 0, Y11, buf, iwork + nx);
  symmetrise(Y11, nx);
  mm('N', 'N', nm, nx, nx, 1.0, C1t, nm, Y11, nx, 0.0, H1, nm);
  mm('N', 'T', nm, nx, nr, 1.0, C2t, nm, Y12, nx, 1.0, H1, nm);
  mm('N', 'N', nm, nr, nx, 1.0, C1t, nm, Y12, nx, 0.0, H2, nm);
  mm('N', 'N', nm, nr, nr, 1.0, C2t, nm, P22t, nr, 1.0, H2, nm);
  double J = 0.0;
  for (size_t i = 0; i < (size_t)nm * nx; ++i) J += H1[i] * C1t[i];
  for (size_t i = 0; i < (size_t)nm * nr; ++i) J += H2[i] * C2t[i];
  out[0] = J;
  if (!gradient) return 0;
  /* the adjoint's blocks: Z11, then Z12; the weights taken back */
  double *Z11 = w; w += xx;
  double *Z12 = w; w += xr;
  double *K1 = w; w += xx;
  double *K2 = w; w += xr;
  mm('T', 'N', nx, nx, nm, -1.0, C1t, nm, C1t, nm, 0.0, R11, nx);
  memset(Z11, 0, xx * sizeof(double));
  for (int p = 0; p < parts; ++p)
    trsyl_block(T[p], cn[p], T[p], cn[p], R11, nx, c0[p], c0[p], 1, Z11, buf, iwork + nx);
  symmetrise(Z11, nx);
  mm('T', 'N', nx, nr, nm, -1.0, C1t, nm, C2t, nm, 0.0, R12, nx);
  mm('N', 'N', nx, nr, nx, -1.0, Z11, nx, Et, nx, 1.0, R12, nx);
  memset(Z12, 0, xr * sizeof(double));
  for (int p = 0; p < parts; ++p)
    trsyl_block(T[p], cn[p], S[p], rn[p], R12, nx, c0[p], r0[p], 1, Z12, buf, iwork + nx);
  mm('N', 'N', nx, nx, nx, 1.0, Z11, nx, Y11, nx, 0.0, K1, nx);
  mm('N', 'T', nx, nx, nr, 1.0, Z12, nx, Y12, nx, 1.0, K1, nx);
  mm('N', 'N', nx, nr, nx, 1.0, Z11, nx, Y12, nx, 0.0, K2, nx);
  mm('N', 'N', nx, nr, nr, 1.0, Z12, nx, P22t, nr, 1.0, K2, nx);
  double *W1 = out + 1, *W2 = W1 + xx, *Y1 = W2 + xr, *Y2 = Y1 + (size_t)nm * nx;
  mm('N', 'N', nx, nx, nx, 1.0, Lf, nx, K1, nx, 0.0, tmp, nx);
  mm('N', 'T', nx, nx, nx, 2.0, tmp, nx, Lf, nx, 0.0, W1, nx);
  mm('N', 'N', nx, nr, nx, 1.0, Lf, nx, K2, nx, 0.0, tmp, nx);
  mm('N', 'T', nx, nr, nr, 2.0, tmp, nx, Rf, nr, 0.0, W2, nx);
  mm('N', 'T', nm, nx, nx, 2.0, H1, nm, Lf, nx, 0.0, Y1, nm);
  mm('N', 'T', nm, nr, nr, 2.0, H2, nm, Rf, nr, 0.0, Y2, nm);
  return 0;
}

/* the workspace of solve_blocks, in doubles */
static long long solve_work(long long nx, long long nr, long long nm, long long ng) {
  long long xx = nx * nx, xr = nx * nr, big = nx > nr ? nx : nr;
  return 2 * xx + nx * big + 2 * xx + 10 * nx + 8 * nx + xx + 3 * xr + nx * ng + nm * nx + nm * nr + 3 * xx +
         nm * nx + nm * nr + (xr > xx ? xr : xx) + 2 * xx + 2 * xr + 64;
}

/* the workspace of dc_screen_evaluate, in doubles */
long long dc_screen_work(long long nx, long long nr, long long nm, long long ng) {
  return solve_work(nx, nr, nm, ng) + nx * nr + nx * ng + nm * nx + nm * nr + 1 + nx * nx + nx * nr +
         nm * (nx + nr) + 8;
}

/* One evaluation of the screen (Screen._evaluate_blocks): from the car's A (nx x nx), its road
 * inputs' columns Br (nx x ni), the road offset X (nx x nr) and the measured rows Cm (nm x nx),
 * Dm (nm x ni) over sqrt(nm)... given as ``m``, with the road's Cr (ni x nr), Ar (nr x nr) and Gr
 * (nr x ng): E = Br Cr - A X + X Ar, G1 = X Gr, C1 = Cm / m, C2 = Dm Cr / m - C1 X, the block solve,
 * and the gradient's weights on the car's rows of the augmented matrix and on the measured rows,
 * taken back through the offset: out = J, Mx = [W1 - W2 X^T, W2] (nx x (nx + nr)), Ym = [Y1 - Y2
 * X^T, Y2] / m (nm x (nx + nr)). Returns as solve_blocks. */
int dc_screen_evaluate(const long long *L, const double *D, const double *A, const double *Br, const double *X,
                       const double *Cm, const double *Dm, const double *Cr, const double *Ar, const double *Gr,
                       int ni, double m, int gradient, double *out, double *work, int *iwork) {
  const int nx = (int)L[0], nr = (int)L[1], nm = (int)L[2], ng = (int)L[3];
  const size_t xx = (size_t)nx * nx, xr = (size_t)nx * nr;
  double *w = work + solve_work(nx, nr, nm, ng);
  double *E = w; w += xr;
  double *G1 = w; w += (size_t)nx * ng;
  double *C1 = w; w += (size_t)nm * nx;
  double *C2 = w; w += (size_t)nm * nr;
  double *res = w;
  mm('N', 'N', nx, nr, ni, 1.0, Br, nx, Cr, ni, 0.0, E, nx);
  mm('N', 'N', nx, nr, nx, -1.0, A, nx, X, nx, 1.0, E, nx);
  mm('N', 'N', nx, nr, nr, 1.0, X, nx, Ar, nr, 1.0, E, nx);
  mm('N', 'N', nx, ng, nr, 1.0, X, nx, Gr, nr, 0.0, G1, nx);
  for (size_t i = 0; i < (size_t)nm * nx; ++i) C1[i] = Cm[i] / m;
  mm('N', 'N', nm, nr, ni, 1.0 / m, Dm, nm, Cr, ni, 0.0, C2, nm);
  mm('N', 'N', nm, nr, nx, -1.0, C1, nm, X, nx, 1.0, C2, nm);
  const int code = solve_blocks(L, D, A, E, G1, C1, C2, gradient, res, work, iwork);
  out[0] = res[0];
  if (code != 0 || !gradient) return code;
  const double *W1 = res + 1, *W2 = W1 + xx, *Y1 = W2 + xr, *Y2 = Y1 + (size_t)nm * nx;
  double *Mx = out + 1, *Ym = Mx + (size_t)nx * (nx + nr);
  memcpy(Mx, W1, xx * sizeof(double));
  mm('N', 'T', nx, nx, nr, -1.0, W2, nx, X, nx, 1.0, Mx, nx);
  memcpy(Mx + xx, W2, xr * sizeof(double));
  for (size_t i = 0; i < (size_t)nm * nx; ++i) Ym[i] = Y1[i] / m;
  mm('N', 'T', nm, nx, nr, -1.0 / m, Y2, nm, X, nx, 1.0, Ym, nm);
  for (size_t i = 0; i < (size_t)nm * nr; ++i) Ym[(size_t)nm * nx + i] = Y2[i] / m;
  return 0;
}
