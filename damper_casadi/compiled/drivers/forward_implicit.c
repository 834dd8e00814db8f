
static ll max_work(ll* a, ll* b, ll* c, int i) {
  ll m = a[i] > b[i] ? a[i] : b[i];
  return m > c[i] ? m : c[i];
}

/* As sweep_forward of an explicit step, each step's stages Z[nz*N] solved to the stage
   residual tol [state units] by sweep_stage0 (the step's own iterations) and at most maxit
   full Newton iterations (sweep_newton), then x_next and c from them (sweep_out);
   info[3]: the largest residual left, the full iterations taken, the steps left above tol.
   Zg (if not NULL): every step's stages from a sweep at a nearby point, where the first full
   iteration starts instead (kept where it lands within a residual of guess_ok).
   R (if not NULL): every step's stage residual left [N].
   progress (if not NULL): the steps done, stored (release) as each step's X and Z are written,
   -1 on a failure: a fused tangent sweep of the same point follows it on another thread. */
int sweep_forward(const double* x0, const double* U, const double* p, double h, ll N,
                  double* X, double* S, double* C, double* Z, double tol, ll maxit, double* info,
                  const double* Zg, double* R, ll* progress) {
  const ll nx = %(nx)d, nue = %(nue)d, nc = %(nc)d, nz = %(nz)d;
  ll s0[4], s1[4], s2[4], sz[4];
  if (work_of(sweep_stage0_work, s0) || work_of(sweep_newton_work, s1) || work_of(sweep_out_work, s2)) return 1;
  for (int i = 0; i < 4; ++i) sz[i] = max_work(s0, s1, s2, i);
  DRIVER_WORK(5, 2);
  double c[%(nc)d], znew[%(nz)d], r = 0.0;
  int flag = 0;
  if (walloc) { flag = 2; goto done; }
  memcpy(X, x0, sizeof(double) * nx);
  for (ll j = 0; j < nc; ++j) S[j] = 0.0;
  info[0] = 0.0; info[1] = 0.0; info[2] = 0.0;
  for (ll k = 0; k < N; ++k) {
    double* zk = Z + k * nz;
    arg[0] = X + k * nx; arg[1] = U + k * nue; arg[2] = p; arg[3] = &h;
    ll it = 0;
    int fresh = 1;
    if (Zg) {  /* the stages of a sweep at a nearby point: one full iteration from them */
      arg[4] = Zg + k * nz; res[0] = zk; res[1] = &r;
      if (sweep_newton(arg, res, iw, w, 0)) { flag = 3; goto done; }
      it = 1;
      fresh = !(r <= %(guess_ok)r);  /* too far: the step's own iterations instead */
    }
    if (fresh) {
      res[0] = zk; res[1] = &r;
      if (sweep_stage0(arg, res, iw, w, 0)) { flag = 3; goto done; }
    }
    while (!(r <= tol) && it < maxit && r == r) {  /* (r == r: a NaN residual stops at once) */
      arg[4] = zk; res[0] = znew; res[1] = &r;
      if (sweep_newton(arg, res, iw, w, 0)) { flag = 3; goto done; }
      memcpy(zk, znew, sizeof(double) * nz);
      ++it;
    }
    info[1] += (double)it;
    if (R) R[k] = r;
    if (!(r <= tol)) info[2] += 1.0;
    if (r != r) info[0] = r;  /* a NaN residual is kept */
    else if (info[0] == info[0] && r > info[0]) info[0] = r;
    arg[4] = zk; res[0] = X + (k + 1) * nx; res[1] = c;
    if (sweep_out(arg, res, iw, w, 0)) { flag = 3; goto done; }
    for (ll j = 0; j < nc; ++j) S[j] += c[j];
    if (C) memcpy(C + k * nc, c, sizeof(double) * nc);
    if (progress) __atomic_store_n(progress, k + 1, __ATOMIC_RELEASE);
  }
done:
  if (progress && flag) __atomic_store_n(progress, -1, __ATOMIC_RELEASE);
  work_free(&wk);
  return flag;
}

