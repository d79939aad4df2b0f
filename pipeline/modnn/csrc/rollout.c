/* The PI-ModNN step loop in C, for float and double (see rollout_body.h and rollout.py).
 * float: exp by range reduction and a Cephes polynomial, branch-free so the window loops
 * vectorise (relative error ~2e-7, below float32 training noise); double: the C library's exp
 * and tanh (the precise path the property tests use). */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

static inline float exp_f32(float v) {
    v = v < -87.0f ? -87.0f : (v > 88.0f ? 88.0f : v); /* not fminf: it blocks SIMD */
    const float kf = (v * 1.44269504088896341f + 12582912.0f) - 12582912.0f; /* round(v/ln2) */
    const float r = (v - kf * 0.693359375f) + kf * 2.12194440e-4f;
    float p = 1.9875691500e-4f;
    p = p * r + 1.3981999507e-3f;
    p = p * r + 8.3334519073e-3f;
    p = p * r + 4.1665795894e-2f;
    p = p * r + 1.6666665459e-1f;
    p = p * r + 5.0000001201e-1f;
    p = p * r * r + r + 1.0f;
    union { int32_t i; float f; } scale = {((int32_t)kf + 127) << 23}; /* 2^kf */
    return p * scale.f;
}

static inline float tanh_f32(float v) { return 1.0f - 2.0f / (exp_f32(2.0f * v) + 1.0f); }

#define REAL float
#define FN(name) name##_f32
#define EXP exp_f32
#define TANH tanh_f32
#include "rollout_body.h"
#undef REAL
#undef FN
#undef EXP
#undef TANH

#define REAL double
#define FN(name) name##_f64
#define EXP exp
#define TANH tanh
#include "rollout_body.h"
