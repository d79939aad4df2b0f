/* One PI-ModNN rollout (forward) and its adjoint recursion (backward), for one REAL type.
 * Included twice by rollout.c (float, double). Time-major layout, windows innermost, so every
 * inner loop runs over the N windows of a batch and vectorises:
 *   (T, N): drive, md, xm, s_x, s_m, s_q, d_q, d_md;   (E, N): keep;   (D, N): preds
 *   (T, F, N): w (the disturbances the GRU sees), d_w
 *   (T, G, N): s_g (r, z, n);   (T, H, N): s_h, s_ghn;   (T, Hf, N): s_a
 * with G = 3H (PyTorch's gate order r, z, n). The maths is model.py's step, term by term; the
 * GRU's input gates (W_ih w + b_ih) are computed here too, step by step, and the backward
 * reduces every parameter gradient over the windows itself (see FN(dots)). */

static inline REAL FN(sigm)(REAL v) { return (REAL)1 / ((REAL)1 + EXP(-v)); }
static inline REAL FN(tanh_)(REAL v) { return TANH(v); }

#define MAXK 24

/* res[k] = sum_n a[n] rows[k][n] for k < K: 32-byte vector partial sums (GCC vector
 * extensions, unaligned loads), four rows at a time so each load of a serves four products;
 * fixed order (deterministic), lanes summed in double at the end. */
typedef REAL FN(vec) __attribute__((vector_size(32), aligned(sizeof(REAL))));
#define VL ((int)(32 / sizeof(REAL)))

static inline double FN(hsum)(FN(vec) v) {
    double s = 0;
    for (int l = 0; l < VL; l++) s += (double)v[l];
    return s;
}

static void FN(dots)(const REAL *restrict a, const REAL *const *rows, int K, size_t N,
                     double *restrict res) {
    const size_t nb = N / VL * VL;
    int k = 0;
    for (; k + 4 <= K; k += 4) {
        const REAL *r0 = rows[k], *r1 = rows[k + 1], *r2 = rows[k + 2], *r3 = rows[k + 3];
        FN(vec) c0 = {0}, c1 = {0}, c2 = {0}, c3 = {0};
        for (size_t n = 0; n < nb; n += VL) {
            const FN(vec) va = *(const FN(vec) *)(a + n);
            c0 += va * *(const FN(vec) *)(r0 + n);
            c1 += va * *(const FN(vec) *)(r1 + n);
            c2 += va * *(const FN(vec) *)(r2 + n);
            c3 += va * *(const FN(vec) *)(r3 + n);
        }
        double s0 = FN(hsum)(c0), s1 = FN(hsum)(c1), s2 = FN(hsum)(c2), s3 = FN(hsum)(c3);
        for (size_t n = nb; n < N; n++) {
            s0 += (double)(a[n] * r0[n]);
            s1 += (double)(a[n] * r1[n]);
            s2 += (double)(a[n] * r2[n]);
            s3 += (double)(a[n] * r3[n]);
        }
        res[k] = s0, res[k + 1] = s1, res[k + 2] = s2, res[k + 3] = s3;
    }
    for (; k < K; k++) {
        const REAL *r0 = rows[k];
        FN(vec) c0 = {0}, c1 = {0};
        size_t n = 0;
        for (; n + 2 * VL <= nb; n += 2 * VL) {  /* two chains: half the FMA latency */
            c0 += *(const FN(vec) *)(a + n) * *(const FN(vec) *)(r0 + n);
            c1 += *(const FN(vec) *)(a + n + VL) * *(const FN(vec) *)(r0 + n + VL);
        }
        for (; n < nb; n += VL) c0 += *(const FN(vec) *)(a + n) * *(const FN(vec) *)(r0 + n);
        double s0 = FN(hsum)(c0) + FN(hsum)(c1);
        for (n = nb; n < N; n++) s0 += (double)(a[n] * r0[n]);
        res[k] = s0;
    }
}

/* res[i K + k] = sum_n A[i][n] rows[k][n] for i < M, k < K (A (M, N) row-major): tiles of
 * 2 rows x 4 rows (8 accumulators), the rest by FN(dots); the same order on every call. */
static void FN(mmt)(const REAL *restrict A, int M, const REAL *const *rows, int K, size_t N,
                    double *restrict res) {
    const size_t nb = N / VL * VL;
    const int k4 = K / 4 * 4;
    int i = 0;
    for (; i + 2 <= M; i += 2) {
        const REAL *a0 = A + i * N, *a1 = a0 + N;
        for (int k = 0; k < k4; k += 4) {
            const REAL *r0 = rows[k], *r1 = rows[k + 1], *r2 = rows[k + 2], *r3 = rows[k + 3];
            FN(vec) c00 = {0}, c01 = {0}, c02 = {0}, c03 = {0};
            FN(vec) c10 = {0}, c11 = {0}, c12 = {0}, c13 = {0};
            for (size_t n = 0; n < nb; n += VL) {
                const FN(vec) x0 = *(const FN(vec) *)(a0 + n), x1 = *(const FN(vec) *)(a1 + n);
                const FN(vec) y0 = *(const FN(vec) *)(r0 + n), y1 = *(const FN(vec) *)(r1 + n);
                const FN(vec) y2 = *(const FN(vec) *)(r2 + n), y3 = *(const FN(vec) *)(r3 + n);
                c00 += x0 * y0, c01 += x0 * y1, c02 += x0 * y2, c03 += x0 * y3;
                c10 += x1 * y0, c11 += x1 * y1, c12 += x1 * y2, c13 += x1 * y3;
            }
            double s[8] = {FN(hsum)(c00), FN(hsum)(c01), FN(hsum)(c02), FN(hsum)(c03),
                           FN(hsum)(c10), FN(hsum)(c11), FN(hsum)(c12), FN(hsum)(c13)};
            for (size_t n = nb; n < N; n++) {
                for (int q = 0; q < 4; q++) {
                    s[q] += (double)(a0[n] * rows[k + q][n]);
                    s[4 + q] += (double)(a1[n] * rows[k + q][n]);
                }
            }
            for (int q = 0; q < 4; q++) res[i * K + k + q] = s[q], res[(i + 1) * K + k + q] = s[4 + q];
        }
        if (k4 < K) {
            FN(dots)(a0, rows + k4, K - k4, N, res + i * K + k4);
            FN(dots)(a1, rows + k4, K - k4, N, res + (i + 1) * K + k4);
        }
    }
    for (; i < M; i++) FN(dots)(A + i * N, rows, K, N, res + i * K);
}

/* C[i][n] = init + sum_j W[i wsi + j wsj] B[j][n] for i < M, j < K (ascending j), where init is
 * C[i][n] itself (acc), bias[i], or 0; C (M, N) and B (K, N) row-major. Tiles of 4 rows x 2
 * vectors keep 8 accumulators in registers, so each load of B serves four products. */
static void FN(mm)(REAL *restrict C, const REAL *restrict W, int wsi, int wsj,
                   const REAL *restrict B, int M, int K, size_t N, const REAL *bias, int acc) {
    const size_t nb = N / (2 * VL) * (2 * VL);
    int i = 0;
    for (; i + 4 <= M; i += 4) {
        REAL *c0 = C + i * N, *c1 = c0 + N, *c2 = c1 + N, *c3 = c2 + N;
        const REAL *w0 = W + i * wsi, *w1_ = w0 + wsi, *w2_ = w1_ + wsi, *w3 = w2_ + wsi;
        for (size_t n = 0; n < nb; n += 2 * VL) {
            FN(vec) a0, a1, b0, b1, d0, d1, e0, e1;
            if (acc) {
                a0 = *(FN(vec) *)(c0 + n), a1 = *(FN(vec) *)(c0 + n + VL);
                b0 = *(FN(vec) *)(c1 + n), b1 = *(FN(vec) *)(c1 + n + VL);
                d0 = *(FN(vec) *)(c2 + n), d1 = *(FN(vec) *)(c2 + n + VL);
                e0 = *(FN(vec) *)(c3 + n), e1 = *(FN(vec) *)(c3 + n + VL);
            } else {
                const REAL z0 = bias ? bias[i] : 0, z1 = bias ? bias[i + 1] : 0;
                const REAL z2 = bias ? bias[i + 2] : 0, z3 = bias ? bias[i + 3] : 0;
                a0 = a1 = (FN(vec)){0} + z0, b0 = b1 = (FN(vec)){0} + z1;
                d0 = d1 = (FN(vec)){0} + z2, e0 = e1 = (FN(vec)){0} + z3;
            }
            for (int j = 0; j < K; j++) {
                const FN(vec) x0 = *(const FN(vec) *)(B + j * N + n);
                const FN(vec) x1 = *(const FN(vec) *)(B + j * N + n + VL);
                const REAL q0 = w0[j * wsj], q1 = w1_[j * wsj], q2 = w2_[j * wsj], q3 = w3[j * wsj];
                a0 += q0 * x0, a1 += q0 * x1, b0 += q1 * x0, b1 += q1 * x1;
                d0 += q2 * x0, d1 += q2 * x1, e0 += q3 * x0, e1 += q3 * x1;
            }
            *(FN(vec) *)(c0 + n) = a0, *(FN(vec) *)(c0 + n + VL) = a1;
            *(FN(vec) *)(c1 + n) = b0, *(FN(vec) *)(c1 + n + VL) = b1;
            *(FN(vec) *)(c2 + n) = d0, *(FN(vec) *)(c2 + n + VL) = d1;
            *(FN(vec) *)(c3 + n) = e0, *(FN(vec) *)(c3 + n + VL) = e1;
        }
        for (int r = 0; r < 4; r++) { /* the last columns, scalar, same order */
            REAL *cr = C + (i + r) * N;
            const REAL *wr = W + (i + r) * wsi;
            for (size_t n = nb; n < N; n++) {
                REAL v = acc ? cr[n] : (bias ? bias[i + r] : 0);
                for (int j = 0; j < K; j++) v += wr[j * wsj] * B[j * N + n];
                cr[n] = v;
            }
        }
    }
    for (; i < M; i++) { /* the last rows: one at a time */
        REAL *restrict cr = C + i * N;
        const REAL *wr = W + i * wsi;
        if (!acc) {
            const REAL z = bias ? bias[i] : 0;
            for (size_t n = 0; n < N; n++) cr[n] = z;
        }
        for (int j = 0; j < K; j++) {
            const REAL wv = wr[j * wsj], *restrict bj = B + j * N;
            for (size_t n = 0; n < N; n++) cr[n] += wv * bj[n];
        }
    }
}
#undef VL

/* Forward over N windows of T steps; save == 0 skips the s_* arrays (no gradient needed). */
void FN(rollout_fwd)(int N, int T, int E, int H, int Hf, int F, int x_into_gru, int save,
                     const REAL *drive, const REAL *md, const REAL *xm, const unsigned char *keep,
                     const REAL *w, const REAL *wih, const REAL *bih, const REAL *wx,
                     const REAL *whh, const REAL *bhh, const REAL *hw, double hb_, const REAL *w1,
                     const REAL *w2, const REAL *b1, double b2_, double k_, double c_, double bm_,
                     double dm_, REAL *preds, REAL *s_x, REAL *s_m, REAL *s_q, REAL *s_a,
                     REAL *s_h, REAL *s_g, REAL *s_ghn) {
    const REAL hb = (REAL)hb_, b2 = (REAL)b2_, k = (REAL)k_, c = (REAL)c_;
    const REAL bm = (REAL)bm_, dm = (REAL)dm_, kc = k + c, mm = (REAL)1 - bm - dm;
    const int G = 3 * H;
    const size_t NN = (size_t)N;
    /* scratch: x m g dx | gi (G) | gh (G) | h0 h1 (H each, zero at start) | gate (G) | a (Hf) | q */
    REAL *buf = calloc(NN * (4 + 2 * G + 2 * H + G + Hf + 1), sizeof(REAL));
    REAL *x = buf, *m = x + NN, *g = m + NN, *dx = g + NN;
    REAL *gi = dx + NN, *gh = gi + NN * G, *hbuf0 = gh + NN * G, *hbuf1 = hbuf0 + NN * H;
    REAL *gate_buf = hbuf1 + NN * H, *a_buf = gate_buf + NN * G, *q_buf = a_buf + NN * Hf;
    const REAL *h_prev = hbuf0; /* h_{-1} = 0 */
    for (size_t n = 0; n < NN; n++) x[n] = m[n] = xm[n];
    for (int t = 0; t < T; t++) {
        const REAL *xm_t = xm + t * NN;
        if (t == E - 1 || (t < E - 1 && !keep)) {
            for (size_t n = 0; n < NN; n++) x[n] = xm_t[n];
        } else if (t < E - 1) {  /* encoder: measured where keep, else the prediction */
            const unsigned char *kp = keep + t * NN;
            for (size_t n = 0; n < NN; n++) x[n] = kp[n] ? xm_t[n] : x[n];
        }
        /* this step's outputs: straight into the saved arrays when saving */
        REAL *h = save ? s_h + (size_t)t * H * NN : (h_prev == hbuf0 ? hbuf1 : hbuf0);
        REAL *gate = save ? s_g + (size_t)t * G * NN : gate_buf;
        REAL *a = save ? s_a + (size_t)t * Hf * NN : a_buf;
        REAL *q = save ? s_q + (size_t)t * NN : q_buf;
        REAL *ghn = save ? s_ghn + (size_t)t * H * NN : gh + 2 * H * NN;
        /* GRU input gates: gi = W_ih w_t + b_ih (+ wx x when x enters the GRU) */
        const REAL *w_t = w + (size_t)t * F * NN;
        FN(mm)(gi, wih, F, 1, w_t, G, F, NN, bih, 0);
        if (x_into_gru) {
            for (int i = 0; i < G; i++) {
                const REAL wxi = wx[i], *restrict xx = x;
                REAL *restrict gii = gi + i * NN;
                for (size_t n = 0; n < NN; n++) gii[n] += wxi * xx[n];
            }
        }
        /* GRU hidden gates: gh = W_hh h_{t-1} + b_hh (the n rows into ghn) */
        FN(mm)(gh, whh, H, 1, h_prev, 2 * H, H, NN, bhh, 0);
        FN(mm)(ghn, whh + 2 * H * H, H, 1, h_prev, H, H, NN, bhh + 2 * H, 0);
        for (size_t n = 0; n < NN; n++) g[n] = hb;
        for (int i = 0; i < H; i++) {
            const REAL *restrict gr = gi + i * NN, *restrict gz = gi + (H + i) * NN;
            const REAL *restrict gn = gi + (2 * H + i) * NN;
            const REAL *restrict hr = gh + i * NN, *restrict hz = gh + (H + i) * NN;
            const REAL *restrict hn = ghn + i * NN, *restrict hp = h_prev + i * NN;
            const REAL hwi = hw[i];
            REAL *restrict hi = h + i * NN, *restrict rr = gate + i * NN;
            REAL *restrict zz = gate + (H + i) * NN, *restrict nv = gate + (2 * H + i) * NN;
            REAL *restrict gg = g;
            /* one transcendental per loop: gcc vectorises these, not a fused one */
            for (size_t n = 0; n < NN; n++) rr[n] = FN(sigm)(gr[n] + hr[n]);
            for (size_t n = 0; n < NN; n++) zz[n] = FN(sigm)(gz[n] + hz[n]);
            for (size_t n = 0; n < NN; n++) nv[n] = FN(tanh_)(gn[n] + rr[n] * hn[n]);
            for (size_t n = 0; n < NN; n++) {
                hi[n] = ((REAL)1 - zz[n]) * nv[n] + zz[n] * hp[n];
                gg[n] += hwi * hi[n];
            }
        }
        h_prev = h;
        for (size_t n = 0; n < NN; n++) {
            q[n] = drive[t * NN + n] + g[n] - kc * x[n] + c * m[n];
            dx[n] = b2;
        }
        for (int j = 0; j < Hf; j++) {
            const REAL w1j = w1[j], b1j = b1[j], w2j = w2[j];
            REAL *restrict aj = a + j * NN, *restrict dxx = dx;
            const REAL *restrict qq = q;
            for (size_t n = 0; n < NN; n++) {
                const REAL v = FN(tanh_)(w1j * qq[n] + b1j);
                aj[n] = v;
                dxx[n] += v * w2j;
            }
        }
        if (save) {
            memcpy(s_x + t * NN, x, NN * sizeof(REAL));
            memcpy(s_m + t * NN, m, NN * sizeof(REAL));
        }
        const REAL *md_t = md + t * NN;
        for (size_t n = 0; n < NN; n++) {
            const REAL x_next = x[n] + dx[n];
            m[n] = mm * m[n] + bm * x[n] + md_t[n];
            x[n] = x_next;
        }
        if (t >= E - 1) memcpy(preds + (size_t)(t - (E - 1)) * NN, x, NN * sizeof(REAL));
    }
    free(buf);
}

/* Adjoints given d(loss)/d(preds): d_q (drive), d_md (mass drive), d_w (the GRU's disturbance
 * inputs; NULL: not wanted), and every parameter gradient, summed over windows and steps into
 * grads (double, zeroed by the caller), in this order:
 *   k c bm dm hb b2 | hw (H) | w1 w2 b1 (Hf each) | W_ih (G x F) | b_ih (G) | wx (G) |
 *   W_hh (G x H) | b_hh (G) */
void FN(rollout_bwd)(int N, int T, int E, int H, int Hf, int F, int x_into_gru,
                     const unsigned char *keep, const REAL *w, const REAL *wih, const REAL *wx,
                     const REAL *whh, const REAL *hw, const REAL *w1, const REAL *w2, double k_,
                     double c_, double bm_, double dm_, const REAL *s_x, const REAL *s_m,
                     const REAL *s_q, const REAL *s_a, const REAL *s_h, const REAL *s_g,
                     const REAL *s_ghn, const REAL *dpreds, REAL *d_q, REAL *d_md, REAL *d_w,
                     double *grads) {
    const REAL k = (REAL)k_, c = (REAL)c_, bm = (REAL)bm_, dm = (REAL)dm_;
    const REAL kc = k + c, mm = (REAL)1 - bm - dm;
    const int G = 3 * H;
    const size_t NN = (size_t)N;
    double *g_k = grads, *g_c = grads + 1, *g_bm = grads + 2, *g_dm = grads + 3;
    double *g_hb = grads + 4, *g_b2 = grads + 5, *g_hw = grads + 6;
    double *g_w1 = g_hw + H, *g_w2 = g_w1 + Hf, *g_b1 = g_w2 + Hf;
    double *g_wih = g_b1 + Hf, *g_bih = g_wih + G * F, *g_wx = g_bih + G;
    double *g_whh = g_wx + G, *g_bhh = g_whh + G * H;
    /* scratch: gx gm g_x dq t1 t2 ones | dh dhp zero (H each) | dgi dgh (G each) | u (Hf) */
    REAL *buf = calloc(NN * (7 + 3 * H + 2 * G + Hf), sizeof(REAL));
    REAL *gx = buf, *gm = gx + NN, *g_x = gm + NN, *dq = g_x + NN, *t1 = dq + NN, *t2 = t1 + NN;
    REAL *ones = t2 + NN, *dh = ones + NN, *dhp = dh + NN * H, *zero = dhp + NN * H;
    REAL *dgi = zero + NN * H, *dgh = dgi + NN * G, *u = dgh + NN * G;
    const REAL *rows[MAXK];
    double res[MAXK];
    const REAL **hrows = malloc((size_t)(H + 1) * sizeof *hrows);
    double *gres = malloc((size_t)G * (H + 1 > F + 2 ? H + 1 : F + 2) * sizeof *gres);
    for (size_t n = 0; n < NN; n++) ones[n] = 1;
    /* steps after the last non-zero d(preds) row have zero adjoints: start below them (a
     * Jacobian row i only runs back from horizon step i) */
    int t_top = T - 1;
    for (; t_top >= E - 1; t_top--) {
        const REAL *dp = dpreds + (size_t)(t_top - (E - 1)) * NN;
        size_t n = 0;
        while (n < NN && dp[n] == 0) n++;
        if (n < NN) break;
    }
    if (t_top < E - 1) t_top = -1; /* no gradient at all */
    for (int t = T - 1; t > t_top; t--) {
        memset(d_q + (size_t)t * NN, 0, NN * sizeof(REAL));
        memset(d_md + (size_t)t * NN, 0, NN * sizeof(REAL));
        if (d_w) memset(d_w + (size_t)t * F * NN, 0, NN * F * sizeof(REAL));
    }
    for (int t = t_top; t >= 0; t--) {
        const REAL *x_t = s_x + t * NN, *m_t = s_m + t * NN, *q_t = s_q + t * NN;
        const REAL *sa = s_a + (size_t)t * Hf * NN, *h_t = s_h + (size_t)t * H * NN;
        if (t >= E - 1) {
            const REAL *dp = dpreds + (size_t)(t - (E - 1)) * NN;
            for (size_t n = 0; n < NN; n++) gx[n] += dp[n];
        }
        /* x' = x + f_A(q); m' = mm m + bm x + md: gx is dL/d f_A(q), gm dL/dm' */
        for (size_t n = 0; n < NN; n++) {
            d_md[t * NN + n] = gm[n];
            t1[n] = x_t[n] - m_t[n];
            g_x[n] = gx[n] + bm * gm[n];
        }
        rows[0] = t1;
        rows[1] = m_t;
        FN(dots)(gm, rows, 2, NN, res);
        *g_bm += res[0];
        *g_dm -= res[1];
        for (size_t n = 0; n < NN; n++) {
            gm[n] = mm * gm[n];
            dq[n] = 0;
        }
        /* f_A: dx = sum_j w2_j tanh(w1_j q + b1_j) + b2 */
        for (int j0 = 0; j0 < Hf; j0 += MAXK - 1) {
            const int jn = Hf - j0 < MAXK - 1 ? Hf - j0 : MAXK - 1;
            rows[0] = ones;
            for (int j = 0; j < jn; j++) rows[1 + j] = sa + (size_t)(j0 + j) * NN;
            FN(dots)(gx, rows, 1 + jn, NN, res);
            if (j0 == 0) *g_b2 += res[0];
            for (int j = 0; j < jn; j++) g_w2[j0 + j] += res[1 + j];
        }
        for (int j = 0; j < Hf; j++) {
            const REAL cj = w2[j] * w1[j], *restrict aj = sa + j * NN, *restrict gxx = gx;
            REAL *restrict uj = u + j * NN, *restrict dqq = dq;
            for (size_t n = 0; n < NN; n++) uj[n] = gxx[n] * ((REAL)1 - aj[n] * aj[n]);
            for (size_t n = 0; n < NN; n++) dqq[n] += cj * uj[n];
        }
        for (int j0 = 0; j0 < Hf; j0 += MAXK) { /* w1_j: w2_j sum u_j q;  b1_j: w2_j sum u_j */
            const int jn = Hf - j0 < MAXK ? Hf - j0 : MAXK;
            for (int j = 0; j < jn; j++) rows[j] = u + (size_t)(j0 + j) * NN;
            FN(dots)(q_t, rows, jn, NN, res);
            for (int j = 0; j < jn; j++) g_w1[j0 + j] += (double)w2[j0 + j] * res[j];
            FN(dots)(ones, rows, jn, NN, res);
            for (int j = 0; j < jn; j++) g_b1[j0 + j] += (double)w2[j0 + j] * res[j];
        }
        /* q = drive + head(h) - (k + c) x + c m */
        for (size_t n = 0; n < NN; n++) {
            d_q[t * NN + n] = dq[n];
            g_x[n] -= kc * dq[n];
            gm[n] += c * dq[n];
            t2[n] = m_t[n] - x_t[n];
        }
        for (int i0 = -3; i0 < H; i0 += MAXK) {
            const int in = H - i0 < MAXK ? H - i0 : MAXK;
            for (int i = 0; i < in; i++) {
                const int ii = i0 + i;
                rows[i] = ii == -3 ? x_t : ii == -2 ? t2 : ii == -1 ? ones : h_t + ii * NN;
            }
            FN(dots)(dq, rows, in, NN, res);
            for (int i = 0; i < in; i++) {
                const int ii = i0 + i;
                if (ii == -3) *g_k -= res[i];
                else if (ii == -2) *g_c += res[i];
                else if (ii == -1) *g_hb += res[i];
                else g_hw[ii] += res[i];
            }
        }
        /* GRU step t: h_t = (1 - z) n + z h_{t-1}; the head adds dq * hw to dL/dh_t */
        const REAL *sg = s_g + (size_t)t * G * NN, *ghn = s_ghn + (size_t)t * H * NN;
        const REAL *hprev = t > 0 ? s_h + (size_t)(t - 1) * H * NN : zero;
        for (int i = 0; i < H; i++) {
            const REAL hwi = hw[i];
            const REAL *restrict r = sg + i * NN, *restrict z = sg + (H + i) * NN;
            const REAL *restrict nv = sg + (2 * H + i) * NN, *restrict hp = hprev + i * NN;
            const REAL *restrict ghi = ghn + i * NN, *restrict dhi = dh + i * NN;
            const REAL *restrict dqq = dq;
            REAL *restrict dpi = dhp + i * NN, *restrict gir = dgi + i * NN;
            REAL *restrict giz = dgi + (H + i) * NN, *restrict gin = dgi + (2 * H + i) * NN;
            REAL *restrict ghnn = dgh + (2 * H + i) * NN;
            /* split in short loops: gcc vectorises these, not one with a dozen streams */
            for (size_t n = 0; n < NN; n++) dpi[n] = dhi[n] + dqq[n] * hwi;  /* dL/dh_t */
            for (size_t n = 0; n < NN; n++)
                gin[n] = dpi[n] * ((REAL)1 - z[n]) * ((REAL)1 - nv[n] * nv[n]);
            for (size_t n = 0; n < NN; n++) giz[n] = dpi[n] * (hp[n] - nv[n]) * z[n] * ((REAL)1 - z[n]);
            for (size_t n = 0; n < NN; n++) gir[n] = gin[n] * ghi[n] * r[n] * ((REAL)1 - r[n]);
            for (size_t n = 0; n < NN; n++) {
                ghnn[n] = gin[n] * r[n];
                dpi[n] *= z[n];
            }
        }
        /* the r and z gates enter as gi + gh: their hidden-gate adjoints are the same rows */
        memcpy(dgh, dgi, NN * 2 * H * sizeof(REAL));
        /* the GRU step's parameter gradients: reductions over the windows */
        const REAL *w_t = w + (size_t)t * F * NN;
        {
            int kk = 0;
            for (int f = 0; f < F; f++) rows[kk++] = w_t + f * NN;
            rows[kk++] = ones;
            if (x_into_gru) rows[kk++] = x_t;
            FN(mmt)(dgi, G, rows, kk, NN, gres);
            for (int i = 0; i < G; i++) {
                for (int f = 0; f < F; f++) g_wih[i * F + f] += gres[i * kk + f];
                g_bih[i] += gres[i * kk + F];
                if (x_into_gru) g_wx[i] += gres[i * kk + F + 1];
            }
            for (int j = 0; j < H; j++) hrows[j] = hprev + j * NN; /* W_hh: h_{t-1}; b_hh: ones */
            hrows[H] = ones;
            FN(mmt)(dgh, G, hrows, H + 1, NN, gres);
            for (int i = 0; i < G; i++) {
                for (int j = 0; j < H; j++) g_whh[i * H + j] += gres[i * (H + 1) + j];
                g_bhh[i] += gres[i * (H + 1) + H];
            }
        }
        if (d_w) FN(mm)(d_w + (size_t)t * F * NN, wih, 1, F, dgi, F, G, NN, NULL, 0);
        FN(mm)(dhp, whh, 1, H, dgh, H, G, NN, NULL, 1); /* dL/dh_{t-1} += W_hh^T dgh */
        if (x_into_gru) FN(mm)(g_x, wx, 0, 1, dgi, 1, G, NN, NULL, 1);
        { /* dL/dh_{t-1} becomes the next (earlier) step's dh */
            REAL *tmp = dh;
            dh = dhp;
            dhp = tmp;
        }
        /* a measured x at step t cuts the path to the previous step's prediction */
        if (t == E - 1 || (t < E - 1 && !keep)) {
            for (size_t n = 0; n < NN; n++) gx[n] = 0;
        } else if (t < E - 1) {
            const unsigned char *kp = keep + t * NN;
            for (size_t n = 0; n < NN; n++) gx[n] = kp[n] ? (REAL)0 : g_x[n];
        } else {
            for (size_t n = 0; n < NN; n++) gx[n] = g_x[n];
        }
    }
    free(buf);
    free(hrows);
    free(gres);
}

#undef MAXK
