
/* Forward over adjoint: the derivative of sweep_adjoint's (lam0, gp) along the tangent Xd of
   (x0d, pd) and the seeds' own tangents (wSd, lamNd): lam0d[nx], gpd[np]. */
int sweep_adjoint_tangent(const double* X, const double* Xd, const double* U, const double* p, double h,
                          ll N, const double* wS, const double* lamN, const double* pd, const double* wSd,
                          const double* lamNd, double* lam0d, double* gpd%(zparam)s) {
  const ll nx = %(nx)d, nue = %(nue)d, np_ = %(np)d;
  ll sz[4];
  if (work_of(sweep_vjp2_work, sz)) return 1;
  DRIVER_WORK(11, 3);
  double lam[%(nx)d], lamd[%(nx)d], prev[%(nx)d], prevd[%(nx)d], gd[%(np)d];
  int flag = 0;
  if (walloc) { flag = 2; goto done; }
  memcpy(lam, lamN, sizeof(double) * nx);
  memcpy(lamd, lamNd, sizeof(double) * nx);
  for (ll j = 0; j < np_; ++j) gpd[j] = 0.0;
  for (ll k = N - 1; k >= 0; --k) {
    arg[0] = X + k * nx; arg[1] = U + k * nue; arg[2] = p; arg[3] = &h; arg[4] = lam; arg[5] = wS;
    arg[6] = Xd + k * nx; arg[7] = pd; arg[8] = lamd; arg[9] = wSd;%(zarg10)s
    res[0] = prev; res[1] = prevd; res[2] = gd;
    if (sweep_vjp2(arg, res, iw, w, 0)) { flag = 3; goto done; }
    memcpy(lam, prev, sizeof(double) * nx);
    memcpy(lamd, prevd, sizeof(double) * nx);
    for (ll j = 0; j < np_; ++j) gpd[j] += gd[j];
  }
  memcpy(lam0d, lamd, sizeof(double) * nx);
done:
  work_free(&wk);
  return flag;
}
