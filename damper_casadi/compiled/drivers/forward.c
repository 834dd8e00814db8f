
/* x0[nx], U[nue*N] (column-major, one column per step), p[np], h;
   X[nx*(N+1)]: every state; S[nc]: the contributions' sums over steps 0..N-1;
   C[nc*N] (if not NULL): every step's contributions. */
int sweep_forward(const double* x0, const double* U, const double* p, double h, ll N,
                  double* X, double* S, double* C) {
  const ll nx = %(nx)d, nue = %(nue)d, nc = %(nc)d;
  ll sz[4];
  if (work_of(sweep_step_work, sz)) return 1;
  DRIVER_WORK(4, 2);
  double c[%(nc)d];
  int flag = 0;
  if (walloc) { flag = 2; goto done; }
  memcpy(X, x0, sizeof(double) * nx);
  for (ll j = 0; j < nc; ++j) S[j] = 0.0;
  for (ll k = 0; k < N; ++k) {
    arg[0] = X + k * nx; arg[1] = U + k * nue; arg[2] = p; arg[3] = &h;
    res[0] = X + (k + 1) * nx; res[1] = c;
    if (sweep_step(arg, res, iw, w, 0)) { flag = 3; goto done; }
    for (ll j = 0; j < nc; ++j) S[j] += c[j];
    if (C) memcpy(C + k * nc, c, sizeof(double) * nc);
  }
done:
  work_free(&wk);
  return flag;
}

