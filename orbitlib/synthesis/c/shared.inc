/* The code the controllers share (pasted into each template by render_template): small dense linear algebra,
 * the model f(z), g(z) and the plant, the finiteness test and, for a series, the gradient of V. ORB_N is the state
 * dimension. */
static double dot(const double *a, const double *b, int len) {
  double acc = 0.0;
  for (int i = 0; i < len; ++i) acc += a[i] * b[i];
  return acc;
}

/* LU with partial pivoting of the n x n row-major A in place; returns det A (0 if singular). */
static double lu(double *A, int *piv) {
  double det = 1.0;
  for (int j = 0; j < ORB_N; ++j) {
    int p = j;
    for (int i = j + 1; i < ORB_N; ++i) if (fabs(A[i * ORB_N + j]) > fabs(A[p * ORB_N + j])) p = i;
    piv[j] = p;
    if (p != j) {
      for (int k = 0; k < ORB_N; ++k) { double t = A[j * ORB_N + k]; A[j * ORB_N + k] = A[p * ORB_N + k]; A[p * ORB_N + k] = t; }
      det = -det;
    }
    double d = A[j * ORB_N + j];
    det *= d;
    if (d == 0.0) return 0.0;
    for (int i = j + 1; i < ORB_N; ++i) {
      double l = A[i * ORB_N + j] /= d;
      for (int k = j + 1; k < ORB_N; ++k) A[i * ORB_N + k] -= l * A[j * ORB_N + k];
    }
  }
  return det;
}

/* Solve A y = b for the factors of lu(), b overwritten by y. */
static void lu_solve(const double *A, const int *piv, double *b) {
  for (int j = 0; j < ORB_N; ++j) { double t = b[j]; b[j] = b[piv[j]]; b[piv[j]] = t; }
  for (int i = 0; i < ORB_N; ++i) for (int k = 0; k < i; ++k) b[i] -= A[i * ORB_N + k] * b[k];
  for (int i = ORB_N - 1; i >= 0; --i) {
    for (int k = i + 1; k < ORB_N; ++k) b[i] -= A[i * ORB_N + k] * b[k];
    b[i] /= A[i * ORB_N + i];
  }
}

/* The model, CasADi-generated (ORB_MODEL in the model file): f(z) (n) and g(z) (n x m, column-major). */
static void model(const double *z, double *f, double *g) {
  const casadi_real *arg[ORB_MODEL_SZ_ARG + 1] = {0};
  casadi_real *res[ORB_MODEL_SZ_RES + 2] = {0};
  casadi_int iw[ORB_MODEL_SZ_IW + 1];
  casadi_real w[ORB_MODEL_SZ_W + 1];
  arg[0] = z;
  res[0] = f;
  res[1] = g;
  ORB_MODEL(arg, res, iw, w, 0);
}

/* The plant z' = f(z) + g(z) u the controller was built for (declared in the controller's header). */
void @NAME@_plant(const double *z, const double *u, double *dz) {
  double f[ORB_N], g[ORB_N * ORB_M];
  model(z, f, g);
  for (int i = 0; i < ORB_N; ++i) {
    dz[i] = f[i];
    for (int j = 0; j < ORB_M; ++j) dz[i] += g[j * ORB_N + i] * u[j];
  }
}

static int finite_state(const double *z) {
  for (int i = 0; i < ORB_N; ++i) if (!isfinite(z[i])) return 0;
  return 1;
}

#ifdef ORB_NB
/* p = dV/dx = (sum_b c_b'(x0) xa^b, sum_b c_b(x0) d(xa^b)/dxa) for V = sum_b c_b(x0) xa^b over the tabled monomials
 * (exponents V_exp, ORB_NB of them, degree <= ORB_DEGREE), from the coefficients cv and their phase derivatives dcv. */
static void series_gradient(const double *xa, const double *cv, const double *dcv, double *p) {
  double pw[ORB_K][ORB_DEGREE + 1];
  for (int i = 0; i < ORB_N; ++i) p[i] = 0.0;
  for (int i = 0; i < ORB_K; ++i) {
    pw[i][0] = 1.0;
    for (int e = 1; e <= ORB_DEGREE; ++e) pw[i][e] = pw[i][e - 1] * xa[i];
  }
  for (int b = 0; b < ORB_NB; ++b) {
    const unsigned char *e = V_exp + b * ORB_K;
    double mon = 1.0;
    for (int i = 0; i < ORB_K; ++i) mon *= pw[i][e[i]];
    p[0] += dcv[b] * mon;
    for (int i = 0; i < ORB_K; ++i) {
      if (!e[i]) continue;
      double d = e[i] * pw[i][e[i] - 1];
      for (int j = 0; j < ORB_K; ++j) if (j != i) d *= pw[j][e[j]];
      p[1 + i] += cv[b] * d;
    }
  }
}
#endif
