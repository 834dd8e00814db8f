
/* The tangent sweep along nd = %(ndir)d directions at once over the states X (the fused
   tangent sweep): seeds x0d[nx*nd], pd[npd*nd] (a column per direction, on the sweep's seeded parameters); XdN[nx*nd] the last
   state's tangents, Sd[nc*nd] the sums' tangents; Cd (if not NULL) every step's contributions'
   tangents, step k's nc x nd block at Cd + k*nc*nd. Each step's derivative function sweep_jvpn
   takes kb = %(nblock)d directions per call (the last block padded with zero seeds, whose
   tangents stay zero); an implicit step's factorisation (sweep_fac) is computed once per step
   and serves every block, and ZD (if not NULL) gets every step's stages' tangents, step k's
   nz x nd block at ZD + k*nz*nd (the next sweep's first-order predictor of its stages); ready
   (if not NULL) is the progress of the forward sweep writing X and Z on another thread: step k
   waits until it is past k (a negative one, its failure, ends this sweep with 4). */
int sweep_tangents(const double* X, const double* U, const double* p, double h, ll N,
                   const double* x0d, const double* pd, double* XdN, double* Sd, double* Cd%(zparam)s%(zdparam)s%(readyparam)s) {
  const ll nx = %(nx)d, nue = %(nue)d, np_ = %(npd)d, nc = %(nc)d, nd = %(ndir)d, kb = %(nblock)d;
  const ll nb = (nd + kb - 1) / kb, ndp = nb * kb;
  ll sz[4];
  if (work_of(sweep_jvpn_work, sz)) return 1;
  %(fac_work)s
  DRIVER_WORK(8, 2);
  double* a = (double*)calloc((size_t)(nx * ndp), sizeof(double));
  double* b = (double*)calloc((size_t)(nx * ndp), sizeof(double));
  double* P = (double*)calloc((size_t)(np_ * ndp), sizeof(double));
  double* cd = (double*)calloc((size_t)(nc * ndp), sizeof(double));
  double* zd = (double*)calloc((size_t)(%(nz)d * ndp), sizeof(double));
  double* F = %(nf)d ? (double*)malloc(sizeof(double) * %(nf)d) : NULL;  /* sweep_fac's numbers */
  int flag = 0;
  if (walloc || !a || !b || !P || !cd || !zd || (%(nf)d && !F)) { flag = 2; goto done; }
  memcpy(a, x0d, sizeof(double) * nx * nd);
  memcpy(P, pd, sizeof(double) * np_ * nd);
  for (ll j = 0; j < nc * nd; ++j) Sd[j] = 0.0;
  for (ll k = 0; k < N; ++k) {
%(readywait)s    arg[0] = X + k * nx; arg[1] = U + k * nue; arg[2] = p; arg[3] = &h;
    %(fac_call)s
    for (ll c = 0; c < nb; ++c) {
      arg[4] = a + c * kb * nx; arg[5] = P + c * kb * np_;%(zarg6)s%(farg7)s
      res[0] = b + c * kb * nx; res[1] = cd + c * kb * nc;%(zdres)s
      if (sweep_jvpn(arg, res, iw, w, 0)) { flag = 3; goto done; }
    }
    for (ll j = 0; j < nc * nd; ++j) Sd[j] += cd[j];
    if (Cd) memcpy(Cd + k * nc * nd, cd, sizeof(double) * nc * nd);
%(zdstore)s    double* t = a; a = b; b = t;
  }
  memcpy(XdN, a, sizeof(double) * nx * nd);
done:
  work_free(&wk); free(a); free(b); free(P); free(cd); free(zd); free(F);
  return flag;
}
