
/* The tangent sweep along nd = %(ndir)d directions at once over the states X (the fused
   tangent sweep: one call of sweep_jvpn per step carries every direction, so an implicit
   step's factorisation serves them all): seeds x0d[nx*nd], pd[np*nd] (a column per
   direction); XdN[nx*nd] the last state's tangents, Sd[nc*nd] the sums' tangents; Cd (if not
   NULL) every step's contributions' tangents, step k's nc x nd block at Cd + k*nc*nd. */
int sweep_tangents(const double* X, const double* U, const double* p, double h, ll N,
                   const double* x0d, const double* pd, double* XdN, double* Sd, double* Cd%(zparam)s) {
  const ll nx = %(nx)d, nue = %(nue)d, nc = %(nc)d, nd = %(ndir)d;
  ll sz[4];
  if (work_of(sweep_jvpn_work, sz)) return 1;
  const double** arg = (const double**)malloc(sizeof(double*) * (sz[0] > 7 ? sz[0] : 7));
  double** res = (double**)malloc(sizeof(double*) * (sz[1] > 2 ? sz[1] : 2));
  ll* iw = (ll*)malloc(sizeof(ll) * (sz[2] > 1 ? sz[2] : 1));
  double* w = (double*)malloc(sizeof(double) * (sz[3] > 1 ? sz[3] : 1));
  double* a = (double*)malloc(sizeof(double) * nx * nd);
  double* b = (double*)malloc(sizeof(double) * nx * nd);
  double* cd = (double*)calloc((size_t)(nc * nd), sizeof(double));
  int flag = 0;
  if (!arg || !res || !iw || !w || !a || !b || !cd) { flag = 2; goto done; }
  memcpy(a, x0d, sizeof(double) * nx * nd);
  for (ll j = 0; j < nc * nd; ++j) Sd[j] = 0.0;
  for (ll k = 0; k < N; ++k) {
    arg[0] = X + k * nx; arg[1] = U + k * nue; arg[2] = p; arg[3] = &h; arg[4] = a; arg[5] = pd;%(zarg6)s
    res[0] = b; res[1] = cd;
    if (sweep_jvpn(arg, res, iw, w, 0)) { flag = 3; goto done; }
    for (ll j = 0; j < nc * nd; ++j) Sd[j] += cd[j];
    if (Cd) memcpy(Cd + k * nc * nd, cd, sizeof(double) * nc * nd);
    double* t = a; a = b; b = t;
  }
  memcpy(XdN, a, sizeof(double) * nx * nd);
done:
  free(arg); free(res); free(iw); free(w); free(a); free(b); free(cd);
  return flag;
}
