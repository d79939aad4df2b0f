/* One PI-ModNN rollout (forward) and its adjoint recursion (backward), for one REAL type.
 * Included twice by rollout.c (float, double). Time-major layout, windows innermost, so every
 * inner loop runs over the N windows of a batch and vectorises:
 *   (T, N): drive, md, xm, s_x, s_m, s_q, d_dx, d_q, d_md;   (E, N): keep;   (D, N): preds
 *   (T, G, N): gi, s_g (r, z, n), d_gi, d_gh;   (T, H, N): s_h, s_ghn;   (T, Hf, N): s_a
 * with G = 3H (PyTorch's gate order r, z, n). The maths is model.py's step, term by term. */

static inline REAL FN(sigm)(REAL v) { return (REAL)1 / ((REAL)1 + EXP(-v)); }
static inline REAL FN(tanh_)(REAL v) { return TANH(v); }

/* Forward over N windows of T steps; save == 0 skips the s_* arrays (no gradient needed). */
void FN(rollout_fwd)(int N, int T, int E, int H, int Hf, int x_into_gru, int save,
                     const REAL *drive, const REAL *md, const REAL *xm, const unsigned char *keep,
                     const REAL *gi, const REAL *wx, const REAL *whh, const REAL *bhh,
                     const REAL *hw, double hb_, const REAL *w1, const REAL *w2, const REAL *b1,
                     double b2_, double k_, double c_, double bm_, double dm_, REAL *preds,
                     REAL *s_x, REAL *s_m, REAL *s_q, REAL *s_a, REAL *s_h, REAL *s_g,
                     REAL *s_ghn) {
    const REAL hb = (REAL)hb_, b2 = (REAL)b2_, k = (REAL)k_, c = (REAL)c_;
    const REAL bm = (REAL)bm_, dm = (REAL)dm_, kc = k + c, mm = (REAL)1 - bm - dm;
    const int G = 3 * H;
    const size_t NN = (size_t)N;
    REAL *buf = calloc(NN * (5 + H + 2 * G + Hf), sizeof(REAL));
    REAL *x = buf, *m = x + NN, *g = m + NN, *q = g + NN, *dx = q + NN;
    REAL *h = dx + NN, *gh = h + NN * H, *gate = gh + NN * G, *a = gate + NN * G;
    for (size_t n = 0; n < NN; n++) x[n] = m[n] = xm[n];
    for (int t = 0; t < T; t++) {
        const REAL *xm_t = xm + t * NN;
        if (t == E - 1 || (t < E - 1 && !keep)) {
            for (size_t n = 0; n < NN; n++) x[n] = xm_t[n];
        } else if (t < E - 1) {  /* encoder: measured where keep, else the prediction */
            const unsigned char *kp = keep + t * NN;
            for (size_t n = 0; n < NN; n++) x[n] = kp[n] ? xm_t[n] : x[n];
        }
        /* GRU step: gh = W_hh h + b_hh */
        for (int i = 0; i < G; i++) {
            REAL *restrict ghi = gh + i * NN;
            for (size_t n = 0; n < NN; n++) ghi[n] = bhh[i];
            for (int j = 0; j < H; j++) {
                const REAL w = whh[i * H + j], *restrict hj = h + j * NN;
                for (size_t n = 0; n < NN; n++) ghi[n] += w * hj[n];
            }
        }
        const REAL *git = gi + (size_t)t * G * NN;
        for (size_t n = 0; n < NN; n++) g[n] = hb;
        for (int i = 0; i < H; i++) {
            const REAL *restrict gr = git + i * NN, *restrict gz = git + (H + i) * NN;
            const REAL *restrict gn = git + (2 * H + i) * NN;
            const REAL *restrict hr = gh + i * NN, *restrict hz = gh + (H + i) * NN;
            const REAL *restrict hn = gh + (2 * H + i) * NN;
            const REAL xr = x_into_gru ? wx[i] : 0, xz = x_into_gru ? wx[H + i] : 0;
            const REAL xn = x_into_gru ? wx[2 * H + i] : 0, hwi = hw[i];
            REAL *restrict hi = h + i * NN, *restrict rr = gate + i * NN;
            REAL *restrict zz = gate + (H + i) * NN, *restrict nv = gate + (2 * H + i) * NN;
            REAL *restrict gg = g;
            const REAL *restrict xx = x;
            /* one transcendental per loop: gcc vectorises these, not a fused one */
            for (size_t n = 0; n < NN; n++) rr[n] = FN(sigm)(gr[n] + xr * xx[n] + hr[n]);
            for (size_t n = 0; n < NN; n++) zz[n] = FN(sigm)(gz[n] + xz * xx[n] + hz[n]);
            for (size_t n = 0; n < NN; n++) nv[n] = FN(tanh_)(gn[n] + xn * xx[n] + rr[n] * hn[n]);
            for (size_t n = 0; n < NN; n++) {
                hi[n] = ((REAL)1 - zz[n]) * nv[n] + zz[n] * hi[n];
                gg[n] += hwi * hi[n];
            }
        }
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
            memcpy(s_q + t * NN, q, NN * sizeof(REAL));
            memcpy(s_a + (size_t)t * Hf * NN, a, NN * Hf * sizeof(REAL));
            memcpy(s_h + (size_t)t * H * NN, h, NN * H * sizeof(REAL));
            memcpy(s_g + (size_t)t * G * NN, gate, NN * G * sizeof(REAL));
            memcpy(s_ghn + (size_t)t * H * NN, gh + 2 * H * NN, NN * H * sizeof(REAL));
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

/* Adjoints of every step's inputs given d(loss)/d(preds): d_dx (the f_A output), d_q (drive and
 * head output), d_md, d_gi (GRU input gates) and d_gh (GRU hidden gates, for W_hh and b_hh).
 * Parameter gradients are reductions of these over (t, n), done by the caller. */
void FN(rollout_bwd)(int N, int T, int E, int H, int Hf, int x_into_gru,
                     const unsigned char *keep, const REAL *wx, const REAL *whh,
                     const REAL *hw, const REAL *w1, const REAL *w2, double k_, double c_,
                     double bm_, double dm_, const REAL *s_a, const REAL *s_h, const REAL *s_g,
                     const REAL *s_ghn, const REAL *dpreds, REAL *d_dx, REAL *d_q, REAL *d_md,
                     REAL *d_gi, REAL *d_gh) {
    const REAL k = (REAL)k_, c = (REAL)c_, bm = (REAL)bm_, dm = (REAL)dm_;
    const REAL kc = k + c, mm = (REAL)1 - bm - dm;
    const int G = 3 * H;
    const size_t NN = (size_t)N;
    REAL *buf = calloc(NN * (4 + 3 * H), sizeof(REAL));
    REAL *gx = buf, *gm = gx + NN, *g_x = gm + NN, *dq = g_x + NN;
    REAL *dh = dq + NN, *dhp = dh + NN * H, *zero = dhp + NN * H;
    for (int t = T - 1; t >= 0; t--) {
        if (t >= E - 1) {
            const REAL *dp = dpreds + (size_t)(t - (E - 1)) * NN;
            for (size_t n = 0; n < NN; n++) gx[n] += dp[n];
        }
        /* x' = x + f_A(q); m' = mm m + bm x + md */
        for (size_t n = 0; n < NN; n++) {
            d_md[t * NN + n] = gm[n];
            d_dx[t * NN + n] = gx[n];
            g_x[n] = gx[n] + bm * gm[n];
            gm[n] = mm * gm[n];
            dq[n] = 0;
        }
        for (int j = 0; j < Hf; j++) {
            const REAL cj = w2[j] * w1[j], *restrict aj = s_a + ((size_t)t * Hf + j) * NN;
            const REAL *restrict gxx = gx;
            REAL *restrict dqq = dq;
            for (size_t n = 0; n < NN; n++) dqq[n] += gxx[n] * cj * ((REAL)1 - aj[n] * aj[n]);
        }
        /* q = drive + head(h) - (k + c) x + c m */
        for (size_t n = 0; n < NN; n++) {
            d_q[t * NN + n] = dq[n];
            g_x[n] -= kc * dq[n];
            gm[n] += c * dq[n];
        }
        /* GRU step t: h_t = (1 - z) n + z h_{t-1}; the head adds dq * hw to dL/dh_t */
        const REAL *sg = s_g + (size_t)t * G * NN, *ghn = s_ghn + (size_t)t * H * NN;
        const REAL *hprev = t > 0 ? s_h + (size_t)(t - 1) * H * NN : zero;
        REAL *dgi = d_gi + (size_t)t * G * NN, *dgh = d_gh + (size_t)t * G * NN;
        for (int i = 0; i < H; i++) {
            const REAL hwi = hw[i];
            const REAL *restrict r = sg + i * NN, *restrict z = sg + (H + i) * NN;
            const REAL *restrict nv = sg + (2 * H + i) * NN, *restrict hp = hprev + i * NN;
            const REAL *restrict ghi = ghn + i * NN, *restrict dhi = dh + i * NN;
            const REAL *restrict dqq = dq;
            REAL *restrict dpi = dhp + i * NN, *restrict gir = dgi + i * NN;
            REAL *restrict giz = dgi + (H + i) * NN, *restrict gin = dgi + (2 * H + i) * NN;
            REAL *restrict ghr = dgh + i * NN, *restrict ghz = dgh + (H + i) * NN;
            REAL *restrict ghnn = dgh + (2 * H + i) * NN;
            /* split in short loops: gcc vectorises these, not one with a dozen streams */
            for (size_t n = 0; n < NN; n++) dpi[n] = dhi[n] + dqq[n] * hwi;  /* dL/dh_t */
            for (size_t n = 0; n < NN; n++)
                gin[n] = dpi[n] * ((REAL)1 - z[n]) * ((REAL)1 - nv[n] * nv[n]);
            for (size_t n = 0; n < NN; n++) giz[n] = dpi[n] * (hp[n] - nv[n]) * z[n] * ((REAL)1 - z[n]);
            for (size_t n = 0; n < NN; n++) gir[n] = gin[n] * ghi[n] * r[n] * ((REAL)1 - r[n]);
            for (size_t n = 0; n < NN; n++) {
                ghr[n] = gir[n];
                ghz[n] = giz[n];
                ghnn[n] = gin[n] * r[n];
                dpi[n] *= z[n];
            }
        }
        for (int i = 0; i < G; i++) {
            const REAL *restrict v = dgh + i * NN;
            for (int j = 0; j < H; j++) {
                const REAL w = whh[i * H + j];
                REAL *restrict dpj = dhp + j * NN;
                for (size_t n = 0; n < NN; n++) dpj[n] += w * v[n];
            }
            if (x_into_gru) {
                const REAL wxi = wx[i], *u = dgi + i * NN;
                for (size_t n = 0; n < NN; n++) g_x[n] += wxi * u[n];
            }
        }
        memcpy(dh, dhp, NN * H * sizeof(REAL));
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
}
