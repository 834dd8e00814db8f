
/* The adjoint sweep over the states X of sweep_forward: seeds w[nc] on the sums and lamN[nx]
   on x_N; lam0[nx] = dS/dx0' w + dxN/dx0' lamN, gp[np] the same for p. */
int sweep_adjoint(const double* X, const double* U, const double* p, double h, ll N,
                  const double* wS, const double* lamN, double* lam0, double* gp%(zparam)s) {
  const ll nx = %(nx)d, nue = %(nue)d, np_ = %(np)d;
  ll sz[4];
  if (work_of(sweep_vjp_work, sz)) return 1;
  DRIVER_WORK(7, 2);
  double lam[%(nx)d], prev[%(nx)d], g[%(np)d];
  int flag = 0;
  if (walloc) { flag = 2; goto done; }
  memcpy(lam, lamN, sizeof(double) * nx);
  for (ll j = 0; j < np_; ++j) gp[j] = 0.0;
  for (ll k = N - 1; k >= 0; --k) {
    arg[0] = X + k * nx; arg[1] = U + k * nue; arg[2] = p; arg[3] = &h; arg[4] = lam; arg[5] = wS;%(zarg6)s
    res[0] = prev; res[1] = g;
    if (sweep_vjp(arg, res, iw, w, 0)) { flag = 3; goto done; }
    memcpy(lam, prev, sizeof(double) * nx);
    for (ll j = 0; j < np_; ++j) gp[j] += g[j];
  }
  memcpy(lam0, lam, sizeof(double) * nx);
done:
  work_free(&wk);
  return flag;
}
