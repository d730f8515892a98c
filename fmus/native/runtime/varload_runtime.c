/* varload native runtime: fmus/base.py (VarloadSlave) and fmus/integrate.py in C. */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "varload_runtime.h"

#define RK4_MAX_STATES 64 /* vl_rk4 keeps its stages on the stack */
#define STATE_HEADER 16   /* "VLS1", uint32 sizeof(VlSaved), uint64 GUID hash */

/* the saved state's bytes are its members' bytes: no padding that could carry stack garbage */
typedef char vl_saved_has_no_padding[sizeof(VlSaved) == sizeof(double) + 3 * sizeof(int) + sizeof(unsigned) + VL_MESSAGE_MAX +
                                     sizeof(((VlSaved *)0)->v) + sizeof(((VlSaved *)0)->x) ? 1 : -1];

/* text into dst[size]: at most size - 1 characters, the rest of dst zeros (size > 0) */
static void copy_text(char *dst, size_t size, const char *text)
{
    size_t n = 0;
    while (n + 1 < size && text[n]) n++;
    memmove(dst, text, n); /* dst may be text (a restored state's own failure) */
    memset(dst + n, 0, size - n);
}

#ifdef VL_COUNT_EXPM
long vl_expm_count = 0;
#endif

/* -- messages ---------------------------------------------------------------------------- */
int vl_error(VlInstance *m, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vsnprintf(m->error, sizeof m->error, format, args);
    va_end(args);
    return 1;
}

/* to the host under the category of its status, if the host enabled it (errors always: the
 * Reference-FMUs' choice, and FMI 2's "fmi2Error: ... the logger has shown the message") */
static void log_message(VlInstance *m, int status, const char *message)
{
    if (m->log && vl_log_shown(m->log_enabled, status))
        m->log(m->log_env, m->instance_name, status, vl_log_category_name(vl_log_category_of(status)),
               message);
}

void vl_log(VlInstance *m, int status, const char *format, ...)
{
    char message[VL_MESSAGE_MAX], line[VL_MESSAGE_MAX + 258];
    va_list args;
    if (!m->log || !vl_log_shown(m->log_enabled, status)) return; /* formatting costs: skip it */
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    snprintf(line, sizeof line, "%.255s: %s", m->instance_name, message);
    log_message(m, status, line);
}

void vl_begin(VlInstance *m, const char *name)
{
    m->call_failed = 0;
    m->call = name;
}

int vl_refuse_in_state(VlInstance *m, VlCall call)
{
    char states[160], where[200];
    unsigned mask = vl_allowed_mask(m->fmi3, m->me, call);
    if (mask)
        snprintf(where, sizeof where, "only in %s", vl_state_list(m->fmi3, mask, states, sizeof states));
    else /* fmi3EnterStepMode: it leaves Event Mode, which no unit has */
        snprintf(where, sizeof where, "nor in any other state of this FMU");
    if (m->s.state == VL_ERROR)
        vl_refuse(m, "%s is not allowed in state error (%s): refused after an earlier error: %s", m->call,
                  where, m->s.failure);
    else
        vl_refuse(m, "%s is not allowed in state %s (%s)", m->call, vl_state_name(m->fmi3, m->s.state), where);
    return 1;
}

int vl_set_logging(VlInstance *m, int logging_on, size_t n, const char *const categories[])
{
    size_t bad = 0;
    if (vl_set_debug_logging(&m->log_enabled, logging_on, n, categories, &bad)) {
        vl_refuse(m, "%s: unknown log category %s (categories[%zu]); this FMU has logEvents, "
                  "logStatusWarning, logStatusDiscard, logStatusError, logStatusFatal, "
                  "logStatusPending and logAll", m->call,
                  categories && categories[bad] ? categories[bad] : "(null)", bad);
        return 1;
    }
    return 0;
}

/* Log "<instance>: <message>" as an error of this call; latch the unit when ``latch``. */
static void report(VlInstance *m, int latch, const char *format, va_list args)
{
    char message[VL_MESSAGE_MAX], line[2 * VL_MESSAGE_MAX];
    vsnprintf(message, sizeof message, format, args);
    if (latch && !m->s.failed) {
        m->s.failed = 1;
        copy_text(m->s.failure, sizeof m->s.failure, message);
    }
    if (latch) m->s.state = VL_ERROR;
    m->call_failed = 1;
    snprintf(line, sizeof line, "%s: %s", m->instance_name, message);
    log_message(m, 3, line);
}

/* A call used wrongly (unknown value reference, a bad state buffer): fmi2Error, but the unit
 * stays usable (no latch), unlike a model error. */
void vl_refuse(VlInstance *m, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    report(m, 0, format, args);
    va_end(args);
}

void vl_fail(VlInstance *m, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    report(m, 1, format, args);
    va_end(args);
}

/* -- Python's repr of a double, by exact integer arithmetic ---------------------------------
 * Burger & Dybvig's free-format algorithm (PLDI 1996) on big integers: the shortest digits that
 * read back as the value (the nearest of them; a tie to the even digit, as Gay's dtoa that
 * Python uses). No printf and no strtod: the C library's locale (its decimal point) never enters. */
#define BIG_LIMBS 40 /* 1280 bits: r, s, m+ stay below 2^1090 for every double */

typedef struct {
    uint32_t d[BIG_LIMBS]; /* little-endian base-2^32 digits */
    int n;                 /* d[n..] are zero */
} Big;

static void big_set(Big *a, uint64_t value)
{
    memset(a, 0, sizeof *a);
    a->d[0] = (uint32_t)value;
    a->d[1] = (uint32_t)(value >> 32);
    a->n = a->d[1] ? 2 : a->d[0] ? 1 : 0;
}

/* a *= k; a carry past the top limb is dropped (cannot happen for a double's r, s, m) */
static void big_mul(Big *a, uint32_t k)
{
    uint64_t carry = 0;
    int i;
    for (i = 0; i < a->n; i++) {
        carry += (uint64_t)a->d[i] * k;
        a->d[i] = (uint32_t)carry;
        carry >>= 32;
    }
    if (carry && a->n < BIG_LIMBS) a->d[a->n++] = (uint32_t)carry;
}

static void big_shl(Big *a, int bits)
{
    for (; bits >= 16; bits -= 16) big_mul(a, 1u << 16);
    if (bits > 0) big_mul(a, 1u << bits);
}

static void big_pow10(Big *a, int k)
{
    for (; k >= 9; k -= 9) big_mul(a, 1000000000u);
    for (; k > 0; k--) big_mul(a, 10u);
}

static int big_cmp(const Big *a, const Big *b)
{
    int i;
    if (a->n != b->n) return a->n < b->n ? -1 : 1;
    for (i = a->n - 1; i >= 0; i--)
        if (a->d[i] != b->d[i]) return a->d[i] < b->d[i] ? -1 : 1;
    return 0;
}

/* out = a + b (out may be a or b) */
static void big_add(Big *out, const Big *a, const Big *b)
{
    uint64_t carry = 0;
    int i, n = a->n > b->n ? a->n : b->n;
    for (i = 0; i < n; i++) {
        carry += (uint64_t)a->d[i] + b->d[i];
        out->d[i] = (uint32_t)carry;
        carry >>= 32;
    }
    for (; i < BIG_LIMBS; i++) out->d[i] = 0;
    if (carry && n < BIG_LIMBS) out->d[n++] = (uint32_t)carry;
    out->n = n;
}

/* a -= b, a >= b */
static void big_sub(Big *a, const Big *b)
{
    int64_t borrow = 0;
    int i;
    for (i = 0; i < a->n; i++) {
        int64_t diff = (int64_t)a->d[i] - (i < b->n ? b->d[i] : 0) - borrow;
        borrow = diff < 0;
        a->d[i] = (uint32_t)(diff + (borrow ? (int64_t)1 << 32 : 0));
    }
    while (a->n > 0 && a->d[a->n - 1] == 0) a->n--;
}

/* a + b compared with c */
static int big_sum_cmp(const Big *a, const Big *b, const Big *c)
{
    Big sum;
    big_add(&sum, a, b);
    return big_cmp(&sum, c);
}

/* The shortest digits (values 0..9) of finite value > 0 and its decimal point: value reads back
 * from 0.d1 d2 ... dn * 10^point. Returns n (at most 17; the loop stops at VL_REPR_DIGITS). */
#define VL_REPR_DIGITS 20
static int shortest_digits(double value, unsigned char *digits, int *point)
{
    Big r, s, mp, mm;
    uint64_t bits, f;
    int be, e, k, n = 0, even, lopsided, low, high, i;
    memcpy(&bits, &value, sizeof bits);
    be = (int)((bits >> 52) & 0x7ff);
    f = bits & ((1ull << 52) - 1);
    if (be) f |= 1ull << 52;
    e = (be ? be : 1) - 1075; /* value = f 2^e exactly */
    even = (f & 1) == 0;      /* round-half-even: the interval's ends read back as value too */
    lopsided = be > 1 && f == 1ull << 52; /* the gap below a power of two is half the gap above */
    big_set(&r, f << (lopsided ? 2 : 1));
    big_set(&s, lopsided ? 4 : 2);
    big_set(&mp, lopsided ? 2 : 1);
    big_set(&mm, 1);
    if (e >= 0) {
        big_shl(&r, e), big_shl(&mp, e), big_shl(&mm, e);
    } else {
        big_shl(&s, -e);
    }
    /* value = r / s, the interval that reads back as value is (r - mm, r + mp) / s */
    k = (int)ceil(log10(value) - 1e-10);
    if (k >= 0) {
        big_pow10(&s, k);
    } else {
        big_pow10(&r, -k), big_pow10(&mp, -k), big_pow10(&mm, -k);
    }
    /* fix the estimate: the smallest k with (r + mp) / s below 1 (at most one step either way) */
    for (i = 0; i < 4 && big_sum_cmp(&r, &mp, &s) >= !even; i++) big_mul(&s, 10), k++;
    for (i = 0; i < 4; i++) {
        Big high10;
        big_add(&high10, &r, &mp);
        big_mul(&high10, 10);
        if (big_cmp(&high10, &s) >= !even) break;
        big_mul(&r, 10), big_mul(&mp, 10), big_mul(&mm, 10), k--;
    }
    *point = k;
    while (n < VL_REPR_DIGITS) {
        unsigned char d = 0;
        big_mul(&r, 10), big_mul(&mp, 10), big_mul(&mm, 10);
        while (d < 10 && big_cmp(&r, &s) >= 0) big_sub(&r, &s), d++;
        low = even ? big_cmp(&r, &mm) <= 0 : big_cmp(&r, &mm) < 0;    /* d ... reads back */
        high = big_sum_cmp(&r, &mp, &s) >= (even ? 0 : 1);            /* d + 1 ... reads back */
        if (!low && !high) {
            digits[n++] = d;
            continue;
        }
        if (low && high) { /* both read back: the nearer, a tie to the even digit */
            Big twice = r;
            int c;
            big_mul(&twice, 2);
            c = big_cmp(&twice, &s);
            high = c > 0 || (c == 0 && (d & 1));
        }
        digits[n++] = (unsigned char)(d + (high ? 1 : 0));
        break;
    }
    for (i = n - 1; i > 0 && digits[i] == 10; i--) digits[i] = 0, digits[i - 1]++; /* never: bounded */
    if (digits[0] == 10) digits[0] = 1, (*point)++;
    while (n > 1 && digits[n - 1] == 0) n--;
    return n;
}

const char *vl_repr(double value, char *buf)
{
    unsigned char digits[VL_REPR_DIGITS];
    char *out = buf;
    int point, count, exponent, i;
    if (isnan(value)) return strcpy(buf, "nan");
    if (isinf(value)) return strcpy(buf, value < 0 ? "-inf" : "inf");
    if (signbit(value)) *out++ = '-';
    if (value == 0.0) return strcpy(out, "0.0"), buf;
    count = shortest_digits(fabs(value), digits, &point);
    if (point <= -4 || point > 16) { /* where Python's repr switches to the exponent form */
        *out++ = (char)('0' + digits[0]);
        if (count > 1) *out++ = '.';
        for (i = 1; i < count; i++) *out++ = (char)('0' + digits[i]);
        exponent = point - 1;
        *out++ = 'e';
        *out++ = exponent < 0 ? '-' : '+';
        exponent = abs(exponent);
        if (exponent >= 100) *out++ = (char)('0' + exponent / 100);
        *out++ = (char)('0' + exponent / 10 % 10);
        *out++ = (char)('0' + exponent % 10);
    } else if (point <= 0) {
        *out++ = '0', *out++ = '.';
        for (i = 0; i < -point; i++) *out++ = '0';
        for (i = 0; i < count; i++) *out++ = (char)('0' + digits[i]);
    } else {
        for (i = 0; i < point || i < count; i++) {
            if (i == point) *out++ = '.';
            *out++ = (char)('0' + (i < count ? digits[i] : 0));
        }
        if (point >= count) *out++ = '.', *out++ = '0';
    }
    *out = '\0'; /* at most 24 characters: "-d.dddddddddddddddde-308" */
    return buf;
}

/* -- integration ------------------------------------------------------------------------- */
int vl_substeps(VlInstance *m, double h, double max_substep, int *n)
{
    char hs[32], ms[32];
    double ratio = h / max_substep, count;
    if (!(ratio <= VL_MAX_SUBSTEPS))
        return vl_error(m, "a communication step of h = %s s needs more than %d RK4 substeps of "
                        "max_substep = %s s: take smaller communication steps or raise max_substep",
                        vl_repr(h, hs), VL_MAX_SUBSTEPS, vl_repr(max_substep, ms));
    count = ceil(ratio - 1e-9);
    *n = count < 1.0 ? 1 : (int)count;
    return 0;
}

int vl_rk4(VlInstance *m, VlRhs f, int nx, double *x, double h, int n)
{
    double y[RK4_MAX_STATES], z[RK4_MAX_STATES], k1[RK4_MAX_STATES], k2[RK4_MAX_STATES],
        k3[RK4_MAX_STATES], k4[RK4_MAX_STATES];
    double dt = h / n;
    int step, i;
    if (nx < 0 || nx > RK4_MAX_STATES)
        return vl_error(m, "vl_rk4: %d states (at most %d)", nx, RK4_MAX_STATES);
    memcpy(y, x, sizeof(double) * (size_t)nx); /* x stays untouched when f fails, as in Python */
    for (step = 0; step < n; step++) {
        if (f(m, y, k1)) return 1;
        for (i = 0; i < nx; i++) z[i] = y[i] + (0.5 * dt) * k1[i];
        if (f(m, z, k2)) return 1;
        for (i = 0; i < nx; i++) z[i] = y[i] + (0.5 * dt) * k2[i];
        if (f(m, z, k3)) return 1;
        for (i = 0; i < nx; i++) z[i] = y[i] + dt * k3[i];
        if (f(m, z, k4)) return 1;
        for (i = 0; i < nx; i++)
            y[i] = y[i] + (dt / 6.0) * (((k1[i] + 2.0 * k2[i]) + 2.0 * k3[i]) + k4[i]);
    }
    memcpy(x, y, sizeof(double) * (size_t)nx);
    return 0;
}

/* -- matrix exponential (Higham 2005, Algorithm 2.3 with degree 13 only) ----------------- */
/* restrict: C never overlaps A or B, so the sums stay in registers (the same sums, in the same order) */
static void matmul(int n, const double *restrict A, const double *restrict B, double *restrict C)
{
    int i, j, k;
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) C[i * n + j] = 0.0;
        for (k = 0; k < n; k++)
            for (j = 0; j < n; j++) C[i * n + j] += A[i * n + k] * B[k * n + j];
    }
}

static double norm1(int n, const double *A)
{
    double best = 0.0, sum;
    int i, j;
    for (j = 0; j < n; j++) {
        for (sum = 0.0, i = 0; i < n; i++) sum += fabs(A[i * n + j]);
        if (sum > best) best = sum;
    }
    return best;
}

/* Solve P X = Q by LU with partial pivoting, X into Q (P destroyed); 1 if P is singular. */
static int solve(int n, double *P, double *Q)
{
    double t, l, sum;
    int i, j, k, pivot;
    for (k = 0; k < n; k++) {
        for (pivot = k, i = k + 1; i < n; i++)
            if (fabs(P[i * n + k]) > fabs(P[pivot * n + k])) pivot = i;
        if (P[pivot * n + k] == 0.0) return 1;
        for (j = 0; j < n && pivot != k; j++) {
            t = P[k * n + j], P[k * n + j] = P[pivot * n + j], P[pivot * n + j] = t;
            t = Q[k * n + j], Q[k * n + j] = Q[pivot * n + j], Q[pivot * n + j] = t;
        }
        for (i = k + 1; i < n; i++) {
            l = P[i * n + k] /= P[k * n + k];
            for (j = k + 1; j < n; j++) P[i * n + j] -= l * P[k * n + j];
            for (j = 0; j < n; j++) Q[i * n + j] -= l * Q[k * n + j];
        }
    }
    for (k = n - 1; k >= 0; k--)
        for (j = 0; j < n; j++) {
            for (sum = Q[k * n + j], i = k + 1; i < n; i++) sum -= P[k * n + i] * Q[i * n + j];
            Q[k * n + j] = sum / P[k * n + k];
        }
    return 0;
}

/* out = c6 A6 + c4 A4 + c2 A2 + c0 I */
static void combine(int n, double *out, double c6, const double *A6, double c4, const double *A4,
                    double c2, const double *A2, double c0)
{
    int i;
    for (i = 0; i < n * n; i++) out[i] = c6 * A6[i] + c4 * A4[i] + c2 * A2[i];
    for (i = 0; i < n; i++) out[i * n + i] += c0;
}

/* 1-norm of |A|^p without forming the power: |A| >= 0, so it is the largest entry of 1^T |A|^p */
static double abs_power_norm1(int n, const double *A, int p, double *v, double *w)
{
    int i, j, k;
    double best = 0.0;
    for (j = 0; j < n; j++) v[j] = 1.0;
    for (k = 0; k < p; k++) {
        for (j = 0; j < n; j++) {
            double sum = 0.0;
            for (i = 0; i < n; i++) sum += v[i] * fabs(A[i * n + j]);
            w[j] = sum;
        }
        memcpy(v, w, sizeof(double) * (size_t)n);
    }
    for (j = 0; j < n; j++) best = v[j] > best ? v[j] : best;
    return best;
}

/* scaling by the norms of powers (Al-Mohy & Higham 2009, as scipy.linalg.expm): a non-normal
 * matrix of large norm (a pre-filter's [[A, B], [0, 0]] h) is not over-scaled, which would
 * cost digits in the squarings */
int vl_expm(int n, const double *A, double *E)
{
    static const double b[14] = {64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                                 1187353796428800.0, 129060195264000.0, 10559470521600.0,
                                 670442572800.0, 33522128640.0, 1323241920.0, 40840800.0,
                                 960960.0, 16380.0, 182.0, 1.0};
    const double theta13 = 4.25, c13 = 113250775606021113483283660800000000.0;
    double *X, *A2, *A4, *A6, *U, *V, *T, eta, d8, d10, alpha;
    int i, nn = n * n, s = 0, failed;
#ifdef VL_COUNT_EXPM
    vl_expm_count++;
#endif
    if (n <= 0) return n < 0;
    for (i = 0; i < nn; i++)
        if (!isfinite(A[i])) return 1;
    if (!(X = malloc(sizeof(double) * ((size_t)nn * 7 + 2 * (size_t)n)))) return 1;
    A2 = X + nn, A4 = A2 + nn, A6 = A4 + nn, U = A6 + nn, V = U + nn, T = V + nn;
    matmul(n, A, A, A2);
    matmul(n, A2, A2, A4);
    matmul(n, A2, A4, A6);
    matmul(n, A4, A4, T);
    d8 = pow(norm1(n, T), 1.0 / 8.0);
    matmul(n, A4, A6, T);
    d10 = pow(norm1(n, T), 1.0 / 10.0);
    eta = fmax(pow(norm1(n, A6), 1.0 / 6.0), d8);
    eta = fmin(eta, fmax(d8, d10));
    if (!isfinite(eta)) { /* the powers overflow: A h is far beyond what a step can mean */
        free(X);
        return 1;
    }
    while (ldexp(eta, -s) > theta13) s++;
    for (i = 0; i < nn; i++) X[i] = ldexp(A[i], -s); /* exact: a power of two */
    /* the truncation bound of the scaled matrix may ask for more squarings (scipy's _ell) */
    alpha = abs_power_norm1(n, X, 27, T + nn, T + nn + n);
    if (alpha > 0.0 && norm1(n, X) > 0.0) {
        double extra = ceil(log2(alpha / (norm1(n, X) * c13) / ldexp(1.0, -53)) / 26.0);
        if (extra > 0.0 && extra < 64.0) {
            s += (int)extra;
            for (i = 0; i < nn; i++) X[i] = ldexp(A[i], -s);
        }
    }
    for (i = 0; i < nn; i++) {
        A2[i] = ldexp(A2[i], -2 * s);
        A4[i] = ldexp(A4[i], -4 * s);
        A6[i] = ldexp(A6[i], -6 * s);
    }
    combine(n, T, b[13], A6, b[11], A4, b[9], A2, 0.0); /* U = X (A6 (b13 A6 + ..) + b7 A6 + ..) */
    matmul(n, A6, T, V);
    combine(n, T, b[7], A6, b[5], A4, b[3], A2, b[1]);
    for (i = 0; i < nn; i++) T[i] += V[i];
    matmul(n, X, T, U);
    combine(n, T, b[12], A6, b[10], A4, b[8], A2, 0.0); /* V = A6 (b12 A6 + ...) + b6 A6 + ... */
    matmul(n, A6, T, V);
    combine(n, T, b[6], A6, b[4], A4, b[2], A2, b[0]);
    for (i = 0; i < nn; i++) {
        T[i] = V[i] + T[i] - U[i]; /* r13 = (V-U) \ (V+U) = I + 2 (V-U) \ U: solve the small part */
        E[i] = 2.0 * U[i];
    }
    failed = solve(n, T, E);
    for (i = 0; i < n; i++) E[i * n + i] += 1.0;
    for (; !failed && s > 0; s--) {
        matmul(n, E, E, T);
        memcpy(E, T, sizeof(double) * (size_t)nn);
    }
    free(X);
    return failed;
}

/* -- y = A x + B u (the pre-filter's products: a loop, not n^2 generated terms) ---------- */
static double vl_dot(int n, const double *a, const double *x)
{
    double s = 0.0;
    int j;
    for (j = 0; j < n; j++) s += a[j] * x[j];
    return s;
}

void vl_affine(int p, int n, int q, const double *A, int lda, const double *x, const double *B, int ldb,
               const double *u, double *y)
{
    /* each row's sums in the same order as row by row (the same doubles), but four rows advance
     * together in registers: four independent chains of additions, not one (2.5x at -O1) */
    int i = 0, j;
    for (; i + 4 <= p; i += 4) {
        const double *a0 = A + (size_t)i * lda, *a1 = a0 + lda, *a2 = a1 + lda, *a3 = a2 + lda;
        const double *b0 = B + (size_t)i * ldb, *b1 = b0 + ldb, *b2 = b1 + ldb, *b3 = b2 + ldb;
        double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0, t0 = 0.0, t1 = 0.0, t2 = 0.0, t3 = 0.0;
        for (j = 0; j < n; j++) {
            double xj = x[j];
            s0 += a0[j] * xj;
            s1 += a1[j] * xj;
            s2 += a2[j] * xj;
            s3 += a3[j] * xj;
        }
        for (j = 0; j < q; j++) {
            double uj = u[j];
            t0 += b0[j] * uj;
            t1 += b1[j] * uj;
            t2 += b2[j] * uj;
            t3 += b3[j] * uj;
        }
        y[i] = s0 + t0;
        y[i + 1] = s1 + t1;
        y[i + 2] = s2 + t2;
        y[i + 3] = s3 + t3;
    }
    for (; i < p; i++) y[i] = vl_dot(n, A + (size_t)i * lda, x) + vl_dot(q, B + (size_t)i * ldb, u);
}

void vl_transpose(int n, const double *E, double *Et)
{
    int i, j;
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) Et[(size_t)j * n + i] = E[(size_t)i * n + j];
}

#if defined(__GNUC__) /* GCC and clang (zig cc): two lanes, each its own row's sum, no FMA (-ffp-contract=off) */
typedef double vl_v2 __attribute__((vector_size(16)));

static vl_v2 vl_load2(const double *a)
{
    vl_v2 v;
    memcpy(&v, a, sizeof v); /* unaligned */
    return v;
}

/* rows i .. i + 7 of M v from M' (M' row j = column j of M): four vectors of two rows, in registers */
static void vl_cols8(int i, int n, const double *Mt, int ld, const double *v, vl_v2 out[4])
{
    vl_v2 s0 = {0.0, 0.0}, s1 = s0, s2 = s0, s3 = s0;
    int j;
    for (j = 0; j < n; j++) {
        const double *c = Mt + (size_t)j * ld + i;
        vl_v2 vj = {v[j], v[j]};
        s0 += vl_load2(c) * vj;
        s1 += vl_load2(c + 2) * vj;
        s2 += vl_load2(c + 4) * vj;
        s3 += vl_load2(c + 6) * vj;
    }
    out[0] = s0, out[1] = s1, out[2] = s2, out[3] = s3;
}

/* rows i and i + 1 of M v */
static vl_v2 vl_cols2(int i, int n, const double *Mt, int ld, const double *v)
{
    vl_v2 s0 = {0.0, 0.0};
    int j;
    for (j = 0; j < n; j++) {
        vl_v2 vj = {v[j], v[j]};
        s0 += vl_load2(Mt + (size_t)j * ld + i) * vj;
    }
    return s0;
}
#endif

#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__)) && !defined(VL_NO_AVX)
/* x86 with AVX (checked at run time): four rows to a vector, each lane its own row's sums in
 * vl_affine's order; AVX has no FMA, so the same doubles as the two-lane and scalar loops
 * (VL_NO_AVX: without it, as tests/test_native.py also builds it) */
#define VL_AVX 1
typedef double vl_v4 __attribute__((vector_size(32)));

/* rows i .. i + 4 k - 1 of M v, k = 4 or 1, into out[0 .. k - 1] */
__attribute__((target("avx"))) static void vl_cols_avx(int i, int k, int n, const double *Mt, int ld,
                                                       const double *v, vl_v4 *out)
{
    vl_v4 s0 = {0.0, 0.0, 0.0, 0.0}, s1 = s0, s2 = s0, s3 = s0, c;
    int j;
    if (k == 4) {
        for (j = 0; j < n; j++) {
            const double *col = Mt + (size_t)j * ld + i;
            vl_v4 vj = {v[j], v[j], v[j], v[j]};
            memcpy(&c, col, sizeof c), s0 += c * vj;
            memcpy(&c, col + 4, sizeof c), s1 += c * vj;
            memcpy(&c, col + 8, sizeof c), s2 += c * vj;
            memcpy(&c, col + 12, sizeof c), s3 += c * vj;
        }
        out[1] = s1, out[2] = s2, out[3] = s3;
    } else {
        for (j = 0; j < n; j++) {
            vl_v4 vj = {v[j], v[j], v[j], v[j]};
            memcpy(&c, Mt + (size_t)j * ld + i, sizeof c), s0 += c * vj;
        }
    }
    out[0] = s0;
}

/* the rows of vl_affine_t it can do four at a time; returns how many */
__attribute__((target("avx"))) static int vl_affine_t_avx(int p, int n, int q, const double *At, int ldat,
                                                          const double *x, const double *Bt, int ldbt,
                                                          const double *u, double *y)
{
    vl_v4 ax[4], bu[4], r;
    int i = 0, k, w;
    while (i + 4 <= p) {
        w = i + 16 <= p ? 4 : 1;
        vl_cols_avx(i, w, n, At, ldat, x, ax);
        vl_cols_avx(i, w, q, Bt, ldbt, u, bu);
        for (k = 0; k < w; k++) {
            r = ax[k] + bu[k];
            memcpy(y + i + 4 * k, &r, sizeof r);
        }
        i += 4 * w;
    }
    /* clean upper halves before the SSE code that follows: without it each SSE instruction after
     * this one paid a transition penalty (the product ran twice as slow as the two-lane loop) */
    __builtin_ia32_vzeroupper();
    return i;
}
#endif

void vl_affine_t(int p, int n, int q, const double *At, int ldat, const double *x, const double *Bt, int ldbt,
                 const double *u, double *y)
{
    int i = 0, j;
#if defined(__GNUC__)
#if defined(VL_AVX)
    if (__builtin_cpu_supports("avx")) i = vl_affine_t_avx(p, n, q, At, ldat, x, Bt, ldbt, u, y);
#endif
    vl_v2 ax[4], bu[4], r;
    int k;
    for (; i + 8 <= p; i += 8) { /* (A x)_i + (B u)_i, each sum whole first: vl_affine's order */
        vl_cols8(i, n, At, ldat, x, ax);
        vl_cols8(i, q, Bt, ldbt, u, bu);
        for (k = 0; k < 4; k++) {
            r = ax[k] + bu[k];
            memcpy(y + i + 2 * k, &r, sizeof r);
        }
    }
    for (; i + 2 <= p; i += 2) {
        r = vl_cols2(i, n, At, ldat, x) + vl_cols2(i, q, Bt, ldbt, u);
        memcpy(y + i, &r, sizeof r);
    }
#endif
    for (; i < p; i++) {
        double s = 0.0, t = 0.0;
        for (j = 0; j < n; j++) s += At[(size_t)j * ldat + i] * x[j];
        for (j = 0; j < q; j++) t += Bt[(size_t)j * ldbt + i] * u[j];
        y[i] = s + t;
    }
}

/* -- the life cycle ---------------------------------------------------------------------- */
static char *copy_string(const char *text)
{
    size_t size = strlen(text ? text : "") + 1;
    char *copy = malloc(size);
    if (copy) memcpy(copy, text ? text : "", size);
    return copy;
}

/* A unit without states or inputs (the Reference) has outputs that are a function of the time and
 * its parameters alone. It keeps those of its last run, and a run after fmi2Reset with the same
 * parameters that asks at the same times reads them back: the same doubles, without the crane
 * reference's exp(A t) (about a third of a crane step). Entries are matched in order, so any other
 * sequence of times is computed, and replaces what it does not match. */
#define VL_MEMO_MAX ((size_t)1 << 21) /* doubles (16 MiB); beyond, computed every time */

static size_t memo_stride(const VlInstance *m)
{
    size_t vr;
    if (VL_N_STATES > 0 || m->me) return 0; /* Model Exchange: a solver's times rarely repeat */
    for (vr = 0; vr < VL_N_VARIABLES; vr++)
        if (vl_variables[vr].role == VL_INPUT) return 0;
    return m->n_outputs ? 2 + m->n_outputs : 0;
}

static int memo_read(VlInstance *m)
{
    const double *e;
    size_t k;
    if (!m->memo_stride || m->memo_cursor >= m->memo_len) return 0;
    e = m->memo + m->memo_cursor * m->memo_stride;
    if (memcmp(&e[0], &m->s.time, sizeof(double)) != 0 || e[1] != (double)m->s.initialized) return 0;
    for (k = 0; k < m->n_outputs; k++) m->s.v[m->output_vr[k]] = e[2 + k];
    m->memo_cursor++;
    return 1;
}

static void memo_write(VlInstance *m)
{
    double *e;
    size_t k;
    if (!m->memo_stride) return;
    if (m->memo_cursor >= m->memo_cap) {
        size_t cap = m->memo_cap ? 2 * m->memo_cap : 1024;
        double *grown;
        if (cap * m->memo_stride > VL_MEMO_MAX) return;
        if (!(grown = realloc(m->memo, sizeof(double) * cap * m->memo_stride))) return;
        m->memo = grown;
        m->memo_cap = cap;
    }
    e = m->memo + m->memo_cursor * m->memo_stride;
    e[0] = m->s.time;
    e[1] = (double)m->s.initialized;
    for (k = 0; k < m->n_outputs; k++) e[2 + k] = m->s.v[m->output_vr[k]];
    m->memo_len = ++m->memo_cursor; /* what followed belonged to another sequence of times */
}

static void start_over(VlInstance *m)
{
    size_t vr;
    memset(&m->s, 0, sizeof m->s);
    memset(m->work, 0, sizeof m->work);
    for (vr = 0; vr < VL_N_VARIABLES; vr++) m->s.v[vr] = vl_variables[vr].start;
    m->s.state = VL_INSTANTIATED;
    m->stop_defined = 0;
    m->stop_time = 0.0;
    m->last_step_status = 0;
    m->config_stale = m->outputs_stale = m->derived_stale = 1;
    m->configured = 0; /* cache[] and memo[] stay: vl_reconfigure keeps them for the same parameters */
    m->memo_cursor = 0;
    m->error[0] = '\0';
}

VlInstance *vl_instantiate(const char *instance_name, const char *resources, VlLogger log,
                           void *log_env, int logging_on, int fmi3, int me)
{
    VlInstance *m = calloc(1, sizeof *m);
    size_t vr;
    if (!m) return NULL;
    m->instance_name = copy_string(instance_name);
    m->resource_location = copy_string(resources);
    if (!m->instance_name || !m->resource_location) {
        free(m->instance_name);
        free(m->resource_location);
        free(m);
        return NULL;
    }
    m->log = log;
    m->log_env = log_env;
    m->log_enabled = logging_on ? VL_LOG_ALL : 0;
    m->fmi3 = fmi3;
    m->me = me;
    m->call = fmi3 ? (me ? "fmi3InstantiateModelExchange" : "fmi3InstantiateCoSimulation") : "fmi2Instantiate";
    m->cache = NULL;
    m->cache_h = NAN;
    m->cache_known = 0;
    for (vr = 0; vr < VL_N_VARIABLES; vr++)
        if (vl_variables[vr].role == VL_OUTPUT) m->output_vr[m->n_outputs++] = (unsigned)vr;
    m->memo_stride = memo_stride(m);
    start_over(m);
    return m;
}

void vl_free(VlInstance *m)
{
    if (!m) return;
    vl_model_free(m);
    free(m->memo);
    free(m->instance_name);
    free(m->resource_location);
    free(m);
}

void vl_transition(VlInstance *m, unsigned to)
{
    char ts[32];
    vl_log(m, 0, "%s: %s -> %s at t = %s s", m->call, vl_state_name(m->fmi3, m->s.state),
           vl_state_name(m->fmi3, to), vl_repr(m->s.time, ts));
    m->s.state = to;
}

void vl_reset(VlInstance *m)
{
    vl_transition(m, VL_INSTANTIATED);
    start_over(m);
}

int vl_setup(VlInstance *m, double start_time, int stop_defined, double stop_time)
{
    char ts[32], ss[32];
    if (!isfinite(start_time) || (stop_defined && !(stop_time >= start_time))) {
        vl_refuse(m, "%s: startTime = %s s and stopTime = %s s (%s): need a finite start, stop >= start",
                  m->call, vl_repr(start_time, ts), vl_repr(stop_time, ss),
                  stop_defined ? "stopTimeDefined" : "not defined");
        return 1;
    }
    m->s.time = start_time;
    m->stop_defined = stop_defined;
    m->stop_time = stop_time;
    return 0;
}

int vl_enter_initialization(VlInstance *m)
{
    vl_transition(m, VL_INITIALIZATION_MODE);
    return 0;
}

int vl_terminate(VlInstance *m)
{
    vl_transition(m, VL_TERMINATED);
    return 0;
}

/* 1 if the parameters in s.v are, bit for bit, those in ``saved`` */
static int parameters_equal(const double *v, const double *saved)
{
    size_t vr;
    for (vr = 0; vr < VL_N_VARIABLES; vr++)
        if ((vl_variables[vr].role == VL_FIXED || vl_variables[vr].role == VL_TUNABLE) &&
            memcmp(&v[vr], &saved[vr], sizeof(double)) != 0)
            return 0;
    return 1;
}

/* base._reconfigure; 1 if it reported an error */
int vl_reconfigure(VlInstance *m)
{
    char ts[32];
    if (!m->config_stale) return 0;
    m->error[0] = '\0';
    m->configured = 0;
    if (vl_model_configure(m)) {
        m->cache_h = NAN;
        m->cache_known = 0;
        m->memo_len = m->memo_cursor = 0;
        vl_fail(m, "bad parameter at t = %s s: %s", vl_repr(m->s.time, ts), m->error);
        return 1;
    }
    /* cache[] and memo[] depend on the parameters (and h) only (fmus/native/trace.py), and they
     * were built from the last successful configure's (configured_v, kept over fmi2Reset) */
    if (!m->cache_known || !parameters_equal(m->s.v, m->configured_v)) {
        m->cache_h = NAN;
        m->memo_len = m->memo_cursor = 0;
        m->cache_known = 1;
    }
    m->config_stale = 0;
    m->configured = 1;
    memcpy(m->configured_v, m->s.v, sizeof m->configured_v);
    return 0;
}

int vl_exit_initialization(VlInstance *m)
{
    int failed = vl_reconfigure(m);
    if (!failed) {
        m->error[0] = '\0';
        if ((failed = vl_model_start(m))) vl_fail(m, "bad initial state: %s", m->error);
    }
    m->s.initialized = 1;
    m->outputs_stale = m->derived_stale = 1;
    if (!failed) vl_transition(m, m->me ? VL_EVENT_MODE : VL_STEP_MODE);
    return failed;
}

/* a failed unit reports NaN rather than a stale, plausible-looking value */
static void outputs_nan(VlInstance *m)
{
    size_t k;
    for (k = 0; k < m->n_outputs; k++) m->s.v[m->output_vr[k]] = NAN;
}

/* base.refresh_outputs; 1 if it reported an error */
int vl_refresh_outputs(VlInstance *m)
{
    char ts[32], vs[32];
    size_t k, vr;
    if (vl_reconfigure(m)) {
        outputs_nan(m);
        return 1;
    }
    if (memo_read(m)) {
        m->outputs_stale = 0;
        return 0;
    }
    m->error[0] = '\0';
    if (vl_model_outputs(m)) {
        vl_fail(m, "at t = %s s: %s", vl_repr(m->s.time, ts), m->error);
        outputs_nan(m);
        return 1;
    }
    for (k = 0; k < m->n_outputs; k++)
        if (!isfinite(m->s.v[vr = m->output_vr[k]])) {
            vl_fail(m, "output %s = %s at t = %s s is not finite", vl_variables[vr].name,
                    vl_repr(m->s.v[vr], vs), vl_repr(m->s.time, ts));
            outputs_nan(m);
            return 1;
        }
    memo_write(m);
    m->outputs_stale = 0;
    return 0;
}

int vl_get(VlInstance *m, size_t vr, double *value)
{
    int failed = 0;
    if (vr >= VL_N_VARIABLES) {
        vl_refuse(m, "unknown value reference %zu", vr);
        *value = NAN;
        return 1;
    }
    if (vl_variables[vr].role == VL_STATE) { /* before initialisation: the start state */
        failed = vl_me_state(m);
        *value = m->s.x[vr - VL_FIRST_STATE];
        return failed;
    }
    if ((vl_variables[vr].role == VL_OUTPUT || vl_variables[vr].role >= VL_DERIVATIVE) && m->s.failed) {
        /* FMI: in the error state a getter is for diagnosis only; an output has no value then */
        if (!m->call_failed)
            vl_refuse(m, "%s: output %s has no value in state error (NaN): %s", m->call,
                      vl_variables[vr].name, m->s.failure);
        *value = NAN;
        return 1;
    }
    if (vl_variables[vr].role == VL_OUTPUT && m->outputs_stale) failed = vl_refresh_outputs(m);
    if (vl_variables[vr].role >= VL_DERIVATIVE && m->derived_stale) failed = vl_me_derived(m);
    *value = m->s.v[vr];
    return failed;
}

int vl_set(VlInstance *m, size_t vr, double value)
{
    char vs[32], ts[32];
    const VlVariable *var = vr < VL_N_VARIABLES ? &vl_variables[vr] : NULL;
    if (!var) {
        vl_refuse(m, "unknown value reference %zu", vr);
        return 1;
    }
    if (var->role == VL_OUTPUT) {
        vl_refuse(m, "cannot set output %s", var->name);
        return 1;
    }
    if (var->role >= VL_STATE) { /* calculated from the start parameters and the inputs */
        vl_refuse(m, "cannot set %s %s%s", var->role == VL_STATE ? "the continuous state" : "the calculated variable",
                  var->name, var->role == VL_STATE ? " (its start is a parameter; Model Exchange: "
                  "SetContinuousStates)" : "");
        return 1;
    }
    if (var->role == VL_INPUT) {
        m->s.v[vr] = value; /* stored anyway, as in Python: the latch already stops the run */
        m->outputs_stale = m->derived_stale = 1;
        if (isfinite(value)) return 0;
        vl_fail(m, "input %s = %s at t = %s s is not finite", var->name, vl_repr(value, vs),
                vl_repr(m->s.time, ts));
        return 1;
    }
    if (var->role == VL_FIXED && !(m->s.state & VL_SET_ANY_VARIABLE)) { /* misuse: no latch */
        vl_refuse(m, "%s: parameter %s is fixed: cannot set it to %s after initialisation (state %s)",
                  m->call, var->name, vl_repr(value, vs), vl_state_name(m->fmi3, m->s.state));
        return 1;
    }
    m->s.v[vr] = value;
    m->config_stale = m->outputs_stale = m->derived_stale = 1;
    return 0;
}

/* "[0.1, nan]": the state as Python prints a list of floats */
static void format_state(const VlInstance *m, char *text, size_t size)
{
    char vs[32];
    size_t used = 0;
    int i;
    for (i = 0; i < VL_N_STATES && used < size; i++)
        used += (size_t)snprintf(text + used, size - used, "%s%s", i ? ", " : "[",
                                 vl_repr(m->s.x[i], vs));
    if (used < size) snprintf(text + used, size - used, "]");
}

int vl_do_step(VlInstance *m, double t, double h)
{
    char ts[32], hs[32], es[32], state[VL_MESSAGE_MAX];
    int i;
    /* t and h are formatted only for a message: vl_repr costs microseconds, a step less */
    switch (vl_check_step(m->s.time, m->stop_defined, m->stop_time, t, h)) { /* misuse: no latch */
    case VL_STEP_OK:
        break;
    case VL_STEP_BAD_SIZE:
        vl_refuse(m, "%s: communication step size %s at t = %s s must be > 0", m->call, vl_repr(h, hs),
                  vl_repr(t, ts));
        return 1;
    case VL_STEP_DISCONTINUOUS:
        vl_refuse(m, "%s: currentCommunicationPoint = %s s does not continue the last step, which "
                  "ended at t = %s s (tolerance %s s)", m->call, vl_repr(t, ts), vl_repr(m->s.time, es),
                  vl_repr(vl_time_tolerance(h, m->s.time), hs));
        return 1;
    case VL_STEP_PAST_STOP:
        vl_refuse(m, "%s: the step from t = %s s (h = %s s) ends past stopTime = %s s", m->call,
                  vl_repr(t, ts), vl_repr(h, hs), vl_repr(m->stop_time, es));
        return 1;
    }
    if (vl_reconfigure(m)) return 1;
    m->error[0] = '\0';
    if (vl_model_step(m, t, h)) {
        vl_fail(m, "during the step from t = %s s (h = %s s): %s", vl_repr(t, ts), vl_repr(h, hs), m->error);
        return 1;
    }
    for (i = 0; i < VL_N_STATES; i++)
        if (!isfinite(m->s.x[i])) { /* fmi2OK with NaN inside would poison every unit downstream */
            format_state(m, state, sizeof state);
            vl_fail(m, "the step from t = %s s (h = %s s) left the state x = %s not finite", vl_repr(t, ts),
                    vl_repr(h, hs), state);
            return 1;
        }
    m->s.time = t + h;
    m->outputs_stale = m->derived_stale = 1;
    return 0;
}

/* -- FMU state --------------------------------------------------------------------------- */
static uint64_t guid_hash(void)
{
    const char *p;
    uint64_t hash = 14695981039346656037u; /* FNV-1a */
    for (p = VL_GUID; *p; p++) hash = (hash ^ (unsigned char)*p) * 1099511628211u;
    return hash;
}

size_t vl_serialized_size(void) { return STATE_HEADER + sizeof(VlSaved); }

int vl_serialize_state(const VlSaved *s, char *buffer, size_t size)
{
    uint32_t saved_size = (uint32_t)sizeof(VlSaved);
    uint64_t hash = guid_hash();
    if (size < vl_serialized_size()) return 1;
    memcpy(buffer, "VLS1", 4);
    memcpy(buffer + 4, &saved_size, 4);
    memcpy(buffer + 8, &hash, 8);
    memcpy(buffer + STATE_HEADER, s, sizeof *s);
    return 0;
}

int vl_serialize(const VlInstance *m, char *buffer, size_t size)
{
    return vl_serialize_state(&m->s, buffer, size);
}

int vl_deserialize_state(VlInstance *m, const char *buffer, size_t size, VlSaved *s)
{
    uint32_t saved_size = 0;
    uint64_t hash = 0;
    unsigned state;
    if (size < STATE_HEADER || memcmp(buffer, "VLS1", 4) != 0) {
        vl_refuse(m, "cannot restore the FMU state: %zu bytes that are not a varload FMU state",
                size);
        return 1;
    }
    memcpy(&saved_size, buffer + 4, 4);
    memcpy(&hash, buffer + 8, 8);
    if (hash != guid_hash()) {
        vl_refuse(m, "cannot restore the FMU state: it was saved by another unit (GUID differs "
                "from %s)", VL_GUID);
        return 1;
    }
    if (saved_size != sizeof(VlSaved) || size != vl_serialized_size()) {
        vl_refuse(m, "cannot restore the FMU state: %zu bytes holding a %lu-byte state, expected %zu "
                "bytes holding %zu", size, (unsigned long)saved_size, vl_serialized_size(),
                sizeof(VlSaved));
        return 1;
    }
    memcpy(&state, buffer + STATE_HEADER + offsetof(VlSaved, state), sizeof state);
    if (state != VL_INSTANTIATED && state != VL_INITIALIZATION_MODE && state != VL_STEP_MODE &&
        state != VL_TERMINATED && state != VL_ERROR && state != VL_EVENT_MODE && state != VL_CONTINUOUS_TIME_MODE) { /* a hand-made buffer: no call would be allowed */
        vl_refuse(m, "cannot restore the FMU state: its life-cycle state %u is none of this FMU's", state);
        return 1;
    }
    memcpy(s, buffer + STATE_HEADER, sizeof *s);
    /* a hand-made buffer must not overrun later messages; zeros after the text, as saved */
    copy_text(s->failure, sizeof s->failure, s->failure);
    return 0;
}

int vl_deserialize(VlInstance *m, const char *buffer, size_t size)
{
    return vl_deserialize_state(m, buffer, size, &m->s);
}

/* 1 if the parameters in s.v are, bit for bit, those the last successful configure had */
static int same_parameters(const VlInstance *m)
{
    return m->configured && parameters_equal(m->s.v, m->configured_v);
}

/* work[] and cache[] depend on the parameters (and h) only, not on the state (fmus/native/trace.py
 * caches an exponential only when its entries are parameters and h): a restored state with the
 * parameters they were built from keeps them, so a rollback master computes no expm per step */
void vl_after_state_restore(VlInstance *m)
{
    m->outputs_stale = m->derived_stale = 1;
    m->config_stale = !same_parameters(m); /* vl_reconfigure keeps cache[] for the same parameters */
}
