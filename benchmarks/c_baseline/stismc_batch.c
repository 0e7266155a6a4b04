/* A scalar C implementation of the batched engine's loop, for the proposed law on the
 * paper's two-link arm: a speed baseline only (robosmc's maths lives in src/robosmc).
 *
 * The same work per scenario-step as robosmc.sim.loop.advance in a batch without noise,
 * torque limits or filter: the shared reference and external torque read from precomputed
 * tables, the ST-ISMC law (docs/model.md §3.6, with the engine's inverse cube root), the
 * nominal inverse dynamics, RK4 with the true forward dynamics (with the engine's sine and
 * cosine), the metric running sums of robosmc.metrics for the paper's table and the
 * disturbance-estimate error d_hat - d (not
 * the high-pass of chatter_hf nor the control-sample sum of chatter_tv), the divergence
 * check. Its tables are filled before it runs, and it keeps no traces.
 * One OpenMP thread team over the scenarios.
 *
 * Built by benchmarks/c_baseline.py with: cc -O3 -march=native -ffp-contract=off -fopenmp
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

/* robosmc._vmath.inv_cbrt, operation for operation: x^(-1/3) by Newton's iteration, without
 * libm's cbrt (a call that the engine's lanes would make one lane at a time). */
static inline double inv_cbrt(double x) {
    const int tiny = x < 2.2250738585072014e-308;
    const double xs = tiny ? x * 18014398509481984.0 : x; /* 2^54 */
    int64_t b;
    memcpy(&b, &xs, sizeof b);
    const double e = (double)((b >> 52) - 1023);
    const int64_t fb = (b & (((int64_t)1 << 52) - 1)) | ((int64_t)1023 << 52);
    double f;
    memcpy(&f, &fb, sizeof f);
    const double q = floor((e + 0.5) * (1.0 / 3.0));
    const double r = e - 3.0 * q;
    const double m = f * (1.0 + r + 0.5 * r * (r - 1.0));
    const double c = r == 0.0 ? 1.0 : (r == 1.0 ? 0.7937005259840998 : 0.6299605249474366);
    double y = (1.37912303 + f * (-0.47289623 + f * 0.09056579)) * c;
    const double m3 = m * (1.0 / 3.0);
    y = y * (4.0 / 3.0 - m3 * (y * y * y));
    y = y * (4.0 / 3.0 - m3 * (y * y * y));
    y = y * (4.0 / 3.0 - m3 * (y * y * y));
    y = y + y * ((1.0 - m * (y * y * y)) * (1.0 / 3.0));
    const int64_t pb = ((int64_t)(-q) + 1023) << 52;
    double p2;
    memcpy(&p2, &pb, sizeof p2);
    return y * p2 * (tiny ? 262144.0 : 1.0); /* 2^18 = (2^54)^(1/3) */
}

/* robosmc._vmath.sin_cos, operation for operation (the engine's sine and cosine: branch-free
 * arithmetic, so that its lane loop vectorizes), so that both loops compute the same numbers. */
static inline void sin_cos(double x, double *s_out, double *c_out) {
    const double h1 = 2.0 * 7.85398125648498535156e-1, h2 = 2.0 * 3.77489470793079817668e-8,
                 h3 = 2.0 * 2.69515142907905952645e-15, two_over_pi = 0.63661977236758134308,
                 rounder = 6755399441055744.0;
    const double S0 = 1.58962301576546568060e-10, S1 = -2.50507477628578072866e-8,
                 S2 = 2.75573136213857245213e-6, S3 = -1.98412698295895385996e-4,
                 S4 = 8.33333333332211858878e-3, S5 = -1.66666666666666307295e-1;
    const double C0 = -1.13585365213876817300e-11, C1 = 2.08757008419747316778e-9,
                 C2 = -2.75573141792967388112e-7, C3 = 2.48015872888517045348e-5,
                 C4 = -1.38888888888730564116e-3, C5 = 4.16666666666665929218e-2;
    double m = (x * two_over_pi + rounder) - rounder; /* IEEE: not folded without fast-math */
    double z = ((x - m * h1) - m * h2) - m * h3;
    double zz = z * z, z4 = zz * zz, z8 = z4 * z4;
    double ps = ((S5 + S4 * zz) + z4 * (S3 + S2 * zz)) + z8 * (S1 + S0 * zz);
    double pc = ((C5 + C4 * zz) + z4 * (C3 + C2 * zz)) + z8 * (C1 + C0 * zz);
    double sin_z = z + (z * zz) * ps, cos_z = (1.0 - 0.5 * zz) + z4 * pc;
    double quarter = m - 4.0 * floor(0.25 * m);
    int swap = quarter == 1.0 || quarter == 3.0;
    double s = swap ? cos_z : sin_z, c = swap ? sin_z : cos_z;
    if (quarter >= 2.0) s = -s;
    if (quarter == 1.0 || quarter == 2.0) c = -c;
    *s_out = s;
    *c_out = c;
}

typedef struct {
    double m11, m12, m22, b1, b2;
} terms_t;

static inline terms_t terms(const double *p, const double *q, double dq1, double dq2) {
    /* p = [l1, l2, m1, m2, J1, J2, g] */
    double l1 = p[0], l2 = p[1], m1 = p[2], m2 = p[3], g = p[6];
    double s1, c1, s2, c2;
    sin_cos(q[0], &s1, &c1);
    sin_cos(q[1], &s2, &c2);
    double c12 = c1 * c2 - s1 * s2;
    terms_t t;
    t.m12 = m2 * l2 * l2 + m2 * l1 * l2 * c2;
    t.m11 = (m1 + m2) * l1 * l1 + m2 * l2 * l2 + 2.0 * m2 * l1 * l2 * c2 + p[4];
    t.m22 = m2 * l2 * l2 + p[5];
    double h = m2 * l1 * l2 * s2;
    double g2 = g * m2 * l2 * c12;
    t.b1 = g * (m1 + m2) * l1 * c1 + g2 - h * (2.0 * dq1 * dq2 + dq2 * dq2);
    t.b2 = g2 + h * dq1 * dq1;
    return t;
}

static inline void forward(const double *p, const double *q, const double *dq,
                           const double *tau, double *out) {
    terms_t t = terms(p, q, dq[0], dq[1]);
    double r1 = tau[0] - t.b1, r2 = tau[1] - t.b2;
    double inv_det = 1.0 / (t.m11 * t.m22 - t.m12 * t.m12);
    out[0] = (t.m22 * r1 - t.m12 * r2) * inv_det;
    out[1] = (t.m11 * r2 - t.m12 * r1) * inv_det;
}

/* ref_tab: (N+1, 3, 2) q_ref, dq_ref, ddq_ref at t_k; dist_tab: (N+1, 2, 2) tau_ext at
 * t_k + dt/2 and t_k+1; tau_ext0: tau_ext(0). p_true: (B, 7); p_nom: (7,); gains: eta1,
 * eta2, k1, k2, k3, k4; first_scored: first sample whose estimate error counts. Outputs:
 * rms (B, 2); the metric sums acc (B, 10, 2): sum e², sum |e|, sum k |e|, sum tau²,
 * max |tau|, total variation of tau, |e_0|, |e_N|, sum (d_hat - d)², scored samples;
 * status (B,). */
void run_batch(int B, const double *p_true, const double *p_nom, const double *gains,
               const double *q0, double dt, long n_steps, long first_scored,
               const double *ref_tab, const double *dist_tab, const double *tau_ext0,
               double bound, int threads, double *rms, double *acc, int *status) {
    const double eta1 = gains[0], eta2 = gains[1], k1 = gains[2], k2 = gains[3],
                 k3 = gains[4], k4 = gains[5];
#pragma omp parallel for schedule(static) num_threads(threads)
    for (int b = 0; b < B; b++) {
        const double *pt = p_true + 7 * b;
        double q[2] = {q0[2 * b], q0[2 * b + 1]}, dq[2] = {0.0, 0.0};
        double iu[2] = {0.0, 0.0}, v[2] = {0.0, 0.0}, de0[2] = {0.0, 0.0};
        double tau[2], tex[2] = {tau_ext0[0], tau_ext0[1]};
        double se2[2] = {0, 0}, sae[2] = {0, 0}, skae[2] = {0, 0}, st2[2] = {0, 0};
        double mt[2] = {0, 0}, tv[2] = {0, 0}, tl[2] = {0, 0};
        double ae0[2] = {0, 0}, aeN[2] = {0, 0}, sest[2] = {0, 0}, nest = 0.0;
        int st = 0;
        for (long k = 0; k <= n_steps; k++) {
            const double *r = ref_tab + 6 * k;
            double e[2] = {q[0] - r[0], q[1] - r[1]}, de[2] = {dq[0] - r[2], dq[1] - r[3]};
            if (k == 0) { de0[0] = de[0]; de0[1] = de[1]; }
            double ne = e[0] * e[0] + e[1] * e[1], nde = de[0] * de[0] + de[1] * de[1];
            double re = ne == 0.0 ? 0.0 : inv_cbrt(ne);
            double rde = nde == 0.0 ? 0.0 : 1.0 / sqrt(sqrt(nde));
            double s[2] = {de[0] - de0[0] - iu[0], de[1] - de0[1] - iu[1]};
            double ns = s[0] * s[0] + s[1] * s[1];
            double r1 = ns == 0.0 ? 0.0 : 1.0 / sqrt(ns), rh = sqrt(r1);
            double w[2], ddc[2], dhat[2];
            for (int i = 0; i < 2; i++) {
                dhat[i] = -v[i];
                double un = -eta1 * e[i] * re - eta2 * de[i] * rde;
                double uc = -k1 * s[i] * rh - k2 * s[i] + v[i];
                double dv = -k3 * s[i] * r1 - k4 * s[i];
                w[i] = un + uc;
                iu[i] += dt * un;
                v[i] += dt * dv;
                ddc[i] = r[4 + i] + w[i];
            }
            terms_t tn = terms(p_nom, q, dq[0], dq[1]);
            tau[0] = tn.m11 * ddc[0] + tn.m12 * ddc[1] + tn.b1;
            tau[1] = tn.m12 * ddc[0] + tn.m22 * ddc[1] + tn.b2;
            double ts[2] = {tau[0] + tex[0], tau[1] + tex[1]}, a1[2], a2[2], a3[2], a4[2];
            forward(pt, q, dq, ts, a1);
            int scored = k >= first_scored;
            if (scored) nest += 1.0;
            for (int i = 0; i < 2; i++) {
                double ae = fabs(e[i]);
                double est = dhat[i] - (a1[i] - r[4 + i] - w[i]);
                if (k == 0) ae0[i] = ae;
                aeN[i] = ae;
                if (scored) sest[i] += est * est;
                se2[i] += e[i] * e[i];
                sae[i] += ae;
                skae[i] += (double)k * ae;
                if (k > 0) tv[i] += fabs(tau[i] - tl[i]);
                st2[i] += tau[i] * tau[i];
                if (fabs(tau[i]) > mt[i]) mt[i] = fabs(tau[i]);
                tl[i] = tau[i];
            }
            if (k == n_steps) break;
            const double *dh = dist_tab + 4 * k;
            double h = 0.5 * dt, qs[2], d2[2], d3[2], d4[2];
            for (int i = 0; i < 2; i++) {
                qs[i] = q[i] + h * dq[i];
                d2[i] = dq[i] + h * a1[i];
                ts[i] = tau[i] + dh[i];
            }
            forward(pt, qs, d2, ts, a2);
            for (int i = 0; i < 2; i++) { qs[i] = q[i] + h * d2[i]; d3[i] = dq[i] + h * a2[i]; }
            forward(pt, qs, d3, ts, a3);
            for (int i = 0; i < 2; i++) {
                qs[i] = q[i] + dt * d3[i];
                d4[i] = dq[i] + dt * a3[i];
                ts[i] = tau[i] + dh[2 + i];
            }
            forward(pt, qs, d4, ts, a4);
            for (int i = 0; i < 2; i++) {
                q[i] += dt / 6.0 * (dq[i] + 2.0 * d2[i] + 2.0 * d3[i] + d4[i]);
                dq[i] += dt / 6.0 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i]);
                tex[i] = dh[2 + i];
                if (!isfinite(q[i]) || !isfinite(dq[i])) st = 1;
                else if (fabs(q[i]) > bound || fabs(dq[i]) > bound) st = 2;
            }
            if (st) break;
        }
        status[b] = st;
        for (int i = 0; i < 2; i++) rms[2 * b + i] = sqrt(se2[i] / (double)(n_steps + 1));
        double *a = acc + 20 * b;
        for (int i = 0; i < 2; i++) {
            a[i] = se2[i];
            a[2 + i] = sae[i];
            a[4 + i] = skae[i];
            a[6 + i] = st2[i];
            a[8 + i] = mt[i];
            a[10 + i] = tv[i];
            a[12 + i] = ae0[i];
            a[14 + i] = aeN[i];
            a[16 + i] = sest[i];
            a[18 + i] = nest;
        }
    }
}
