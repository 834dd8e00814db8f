
/* The tangent sweep along (x0d, pd) over the states X: Xd[nx*(N+1)], Sd[nc];
   Cd[nc*N] (if not NULL): every step's contributions' tangents. */
int sweep_tangent(const double* X, const double* U, const double* p, double h, ll N,
                  const double* x0d, const double* pd, double* Xd, double* Sd, double* Cd%(zparam)s) {
  const ll nx = %(nx)d, nue = %(nue)d, nc = %(nc)d;
  ll sz[4];
  if (work_of(sweep_jvp_work, sz)) return 1;
  DRIVER_WORK(7, 2);
  double cd[%(nc)d];
  int flag = 0;
  if (walloc) { flag = 2; goto done; }
  memcpy(Xd, x0d, sizeof(double) * nx);
  for (ll j = 0; j < nc; ++j) Sd[j] = 0.0;
  for (ll k = 0; k < N; ++k) {
    arg[0] = X + k * nx; arg[1] = U + k * nue; arg[2] = p; arg[3] = &h; arg[4] = Xd + k * nx; arg[5] = pd;%(zarg6)s
    res[0] = Xd + (k + 1) * nx; res[1] = cd;
    if (sweep_jvp(arg, res, iw, w, 0)) { flag = 3; goto done; }
    for (ll j = 0; j < nc; ++j) Sd[j] += cd[j];
    if (Cd) memcpy(Cd + k * nc, cd, sizeof(double) * nc);
  }
done:
  work_free(&wk);
  return flag;
}

