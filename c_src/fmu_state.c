/*
 * fmu_state.c - the byte layout of a saved FMU state.
 *
 * fmi2GetFMUstate, fmi2SetFMUstate and (de)serialisation all use this one layout, so the
 * in-memory snapshot and the serialised bytes are the same thing and are checked the same way.
 *
 * Header (native byte order, packed field by field):
 *   magic[8] "H2FMUST1", u32 version, u32 byte-order mark, guid[64] (zero padded),
 *   u32 nx, nu, np, nref, n_solver_params, reserved, u64 payload bytes, u64 FNV-1a checksum
 * Payload:
 *   i32 mode, last_step_status, t_stop_defined, jac_valid, jac_age, stiff, stiff_hits,
 *       calm_hits, dwell
 *   i64 steps, rejected, rhs, jac, lu, explicit_steps, switches
 *   f64 t, t_stop, init_res, h_next, h_acc, err_acc,
 *       x[nx], u[nu], udot[nu], p[np], ref[nref], sp[n_solver_params], J[nx*nx],
 *       Ju[nx*nu], Ju_ok[nu], ev_side[nz], sp_set[n_solver_params]
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "h2fmu_instance.h"

#define H2_STATE_MAGIC "H2FMUST1"     /* 8 characters, no terminator stored */
#define H2_STATE_VERSION 5u           /* bump when the layout changes (2: udot, Ju added; 3:
                                         DOPRI5 / AUTO memory and counters; 4: ev_side, the
                                         event indicators' sides at the last ME event; 5:
                                         solver_preset and sp_set, who set each solver
                                         parameter) */
#define H2_STATE_BOM 0x01020304u      /* reads differently on a machine of other byte order */
#define H2_STATE_GUID_LEN 64          /* bytes reserved for the GUID string */
#define H2_STATE_HEADER (8 + 4 + 4 + H2_STATE_GUID_LEN + 6 * 4 + 8 + 8)
#define H2_STATE_N_I32 9
#define H2_STATE_N_I64 7
#define H2_STATE_N_F64 6
#define FNV_OFFSET 14695981039346656037ull /* FNV-1a 64-bit offset basis */
#define FNV_PRIME 1099511628211ull         /* FNV-1a 64-bit prime */

static uint64_t fnv1a(const unsigned char *p, size_t n)
{
    uint64_t h = FNV_OFFSET;
    size_t i;
    for (i = 0; i < n; ++i) {
        h ^= p[i];
        h *= FNV_PRIME;
    }
    return h;
}

static size_t n_doubles(const H2Model *m)
{
    return H2_STATE_N_F64 + (size_t)m->nx + 2 * (size_t)m->nu + m->np + m->nref + H2_SP_COUNT +
           (size_t)m->nx * m->nx + (size_t)m->nx * m->nu + m->nu + m->nz + H2_SP_COUNT;
}

static size_t payload_size(const H2Model *m)
{
    return 4 * H2_STATE_N_I32 + 8 * H2_STATE_N_I64 + 8 * n_doubles(m);
}

size_t h2_state_size(const H2Model *m) { return H2_STATE_HEADER + payload_size(m); }

static unsigned char *put(unsigned char *p, const void *src, size_t n)
{
    memcpy(p, src, n);
    return p + n;
}

static const unsigned char *get(const unsigned char *p, void *dst, size_t n)
{
    memcpy(dst, p, n);
    return p + n;
}

void h2_state_write(const H2Instance *S, unsigned char *buf)
{
    const H2Model *m = S->model;
    const H2Values *v = &S->v;
    unsigned char *p = buf + H2_STATE_HEADER, *payload = p;
    char guid[H2_STATE_GUID_LEN];
    uint32_t u32;
    uint64_t u64;
    int32_t i32[H2_STATE_N_I32];
    int64_t i64[H2_STATE_N_I64];
    double f64[H2_STATE_N_F64];

    i32[0] = v->mode;
    i32[1] = v->last_step_status;
    i32[2] = v->t_stop_defined;
    i32[3] = v->rmem.jac_valid;
    i32[4] = v->rmem.jac_age;
    i32[5] = v->rmem.stiff;
    i32[6] = v->rmem.stiff_hits;
    i32[7] = v->rmem.calm_hits;
    i32[8] = v->rmem.dwell;
    i64[0] = v->stats.steps;
    i64[1] = v->stats.rejected;
    i64[2] = v->stats.rhs;
    i64[3] = v->stats.jac;
    i64[4] = v->stats.lu;
    i64[5] = v->stats.explicit_steps;
    i64[6] = v->stats.switches;
    f64[0] = v->t;
    f64[1] = v->t_stop;
    f64[2] = v->init_res;
    f64[3] = v->rmem.h_next;
    f64[4] = v->rmem.h_acc;
    f64[5] = v->rmem.err_acc;
    p = put(p, i32, sizeof(i32));
    p = put(p, i64, sizeof(i64));
    p = put(p, f64, sizeof(f64));
    p = put(p, v->x, sizeof(double) * (size_t)m->nx);
    p = put(p, v->u, sizeof(double) * (size_t)m->nu);
    p = put(p, v->udot, sizeof(double) * (size_t)m->nu);
    p = put(p, v->p, sizeof(double) * (size_t)m->np);
    p = put(p, v->ref, sizeof(double) * (size_t)m->nref);
    p = put(p, v->sp, sizeof(double) * H2_SP_COUNT);
    p = put(p, S->rw.J, sizeof(double) * (size_t)m->nx * m->nx);
    p = put(p, v->Ju, sizeof(double) * (size_t)m->nx * m->nu);
    p = put(p, v->Ju_ok, sizeof(double) * (size_t)m->nu);
    p = put(p, v->ev_side, sizeof(double) * (size_t)m->nz);
    p = put(p, v->sp_set, sizeof(double) * H2_SP_COUNT);

    p = buf;
    p = put(p, H2_STATE_MAGIC, 8);
    u32 = H2_STATE_VERSION;
    p = put(p, &u32, 4);
    u32 = H2_STATE_BOM;
    p = put(p, &u32, 4);
    memset(guid, 0, sizeof(guid));
    strncpy(guid, m->guid, sizeof(guid) - 1);
    p = put(p, guid, sizeof(guid));
    u32 = (uint32_t)m->nx;
    p = put(p, &u32, 4);
    u32 = (uint32_t)m->nu;
    p = put(p, &u32, 4);
    u32 = (uint32_t)m->np;
    p = put(p, &u32, 4);
    u32 = (uint32_t)m->nref;
    p = put(p, &u32, 4);
    u32 = (uint32_t)H2_SP_COUNT;
    p = put(p, &u32, 4);
    u32 = 0;
    p = put(p, &u32, 4);
    u64 = (uint64_t)payload_size(m);
    p = put(p, &u64, 8);
    u64 = fnv1a(payload, payload_size(m));
    put(p, &u64, 8);
}

static int valid_mode(int32_t mode)
{
    return mode > 0 && mode <= H2_MODE_TERMINATED && (mode & (mode - 1)) == 0;
}

int h2_state_check(const H2Instance *S, const unsigned char *buf, size_t size, char *msg,
                   size_t msg_len)
{
    const H2Model *m = S->model;
    const unsigned char *p = buf;
    char guid[H2_STATE_GUID_LEN + 1], want[H2_STATE_GUID_LEN];
    uint32_t version, bom, dims[6];
    uint64_t psize, sum;
    int32_t i32[H2_STATE_N_I32];
    const unsigned char *vals;
    int k;

    if (!buf || size < H2_STATE_HEADER) {
        snprintf(msg, msg_len, "serialised FMU state of %lu bytes is too short (expected %lu)",
                 (unsigned long)size, (unsigned long)h2_state_size(m));
        return -1;
    }
    if (memcmp(p, H2_STATE_MAGIC, 8) != 0) {
        snprintf(msg, msg_len, "bytes are not a serialised FMU state of this library (bad magic)");
        return -1;
    }
    p += 8;
    p = get(p, &version, 4);
    p = get(p, &bom, 4);
    if (bom != H2_STATE_BOM) {
        snprintf(msg, msg_len, "serialised FMU state was written with another byte order");
        return -1;
    }
    if (version != H2_STATE_VERSION) {
        snprintf(msg, msg_len, "serialised FMU state has layout version %u, expected %u",
                 (unsigned)version, H2_STATE_VERSION);
        return -1;
    }
    p = get(p, guid, H2_STATE_GUID_LEN);
    guid[H2_STATE_GUID_LEN] = '\0';
    memset(want, 0, sizeof(want)); /* the field as h2_state_write pads it: every byte counts */
    strncpy(want, m->guid, H2_STATE_GUID_LEN - 1);
    if (memcmp(guid, want, H2_STATE_GUID_LEN) != 0) {
        if (strncmp(guid, want, H2_STATE_GUID_LEN) == 0)
            snprintf(msg, msg_len, "serialised FMU state is corrupted (GUID field padding)");
        else
            snprintf(msg, msg_len, "serialised FMU state belongs to GUID %.64s, this FMU is %s",
                     guid, m->guid);
        return -1;
    }
    for (k = 0; k < 6; ++k) p = get(p, &dims[k], 4);
    if (dims[0] != (uint32_t)m->nx || dims[1] != (uint32_t)m->nu || dims[2] != (uint32_t)m->np ||
        dims[3] != (uint32_t)m->nref || dims[4] != (uint32_t)H2_SP_COUNT || dims[5] != 0u) {
        snprintf(msg, msg_len,
                 "serialised FMU state has sizes nx=%u nu=%u np=%u nref=%u nsp=%u reserved=%u, "
                 "expected %d %d %d %d %d 0",
                 (unsigned)dims[0], (unsigned)dims[1], (unsigned)dims[2], (unsigned)dims[3],
                 (unsigned)dims[4], (unsigned)dims[5], m->nx, m->nu, m->np, m->nref,
                 H2_SP_COUNT);
        return -1;
    }
    p = get(p, &psize, 8);
    p = get(p, &sum, 8);
    if (psize != (uint64_t)payload_size(m) || size != h2_state_size(m)) {
        snprintf(msg, msg_len, "serialised FMU state has %lu bytes, expected %lu",
                 (unsigned long)size, (unsigned long)h2_state_size(m));
        return -1;
    }
    if (fnv1a(p, (size_t)psize) != sum) {
        snprintf(msg, msg_len, "serialised FMU state is corrupted (checksum mismatch)");
        return -1;
    }
    get(p, i32, sizeof(i32));
    if (!valid_mode(i32[0]) || i32[1] < (int32_t)fmi2OK || i32[1] > (int32_t)fmi2Pending) {
        snprintf(msg, msg_len, "serialised FMU state holds an invalid mode %d", (int)i32[0]);
        return -1;
    }
    /* every stored real must be finite; parameters and inputs must lie in their ranges */
    vals = p + 4 * H2_STATE_N_I32 + 8 * H2_STATE_N_I64;
    {
        size_t nd = n_doubles(m), i;
        const size_t off_u = H2_STATE_N_F64 + (size_t)m->nx, off_p = off_u + 2 * (size_t)m->nu;
        const size_t off_sp = off_p + m->np + m->nref;
        for (i = 0; i < nd; ++i) {
            double d;
            memcpy(&d, vals + 8 * i, 8);
            if (!isfinite(d)) {
                snprintf(msg, msg_len, "serialised FMU state holds a non-finite value (item %lu)",
                         (unsigned long)i);
                return -1;
            }
        }
        for (i = nd - H2_SP_COUNT; i < nd; ++i) { /* sp_set: an H2SetBy */
            double d;
            memcpy(&d, vals + 8 * i, 8);
            if (d != (double)H2_SET_START && d != (double)H2_SET_EXPERIMENT &&
                d != (double)H2_SET_MASTER) {
                snprintf(msg, msg_len, "serialised FMU state holds an invalid solver parameter "
                         "origin %g (item %lu)", d, (unsigned long)i);
                return -1;
            }
        }
        for (k = 0; k < m->nvars; ++k) {
            const H2VarInfo *vi = &m->vars[k];
            size_t off;
            double d;
            if (vi->kind == H2_KIND_INPUT)
                off = off_u + vi->index;
            else if (vi->kind == H2_KIND_PARAM)
                off = off_p + vi->index;
            else if (vi->kind == H2_KIND_SOLVER)
                off = off_sp + vi->index;
            else
                continue;
            memcpy(&d, vals + 8 * off, 8);
            if (d < vi->min || d > vi->max) {
                snprintf(msg, msg_len,
                         "serialised FMU state holds %s = %.16g, outside [%g, %g] %s", vi->name,
                         d, vi->min, vi->max, vi->unit);
                return -1;
            }
        }
    }
    return 0;
}

int h2_state_mode(const unsigned char *buf)
{
    int32_t mode;
    memcpy(&mode, buf + H2_STATE_HEADER, 4);
    return (int)mode;
}

void h2_state_read(H2Instance *S, const unsigned char *buf)
{
    const H2Model *m = S->model;
    H2Values *v = &S->v;
    const unsigned char *p = buf + H2_STATE_HEADER;
    int32_t i32[H2_STATE_N_I32];
    int64_t i64[H2_STATE_N_I64];
    double f64[H2_STATE_N_F64];

    p = get(p, i32, sizeof(i32));
    p = get(p, i64, sizeof(i64));
    p = get(p, f64, sizeof(f64));
    p = get(p, v->x, sizeof(double) * (size_t)m->nx);
    p = get(p, v->u, sizeof(double) * (size_t)m->nu);
    p = get(p, v->udot, sizeof(double) * (size_t)m->nu);
    p = get(p, v->p, sizeof(double) * (size_t)m->np);
    p = get(p, v->ref, sizeof(double) * (size_t)m->nref);
    p = get(p, v->sp, sizeof(double) * H2_SP_COUNT);
    p = get(p, S->rw.J, sizeof(double) * (size_t)m->nx * m->nx);
    p = get(p, v->Ju, sizeof(double) * (size_t)m->nx * m->nu);
    p = get(p, v->Ju_ok, sizeof(double) * (size_t)m->nu);
    p = get(p, v->ev_side, sizeof(double) * (size_t)m->nz);
    get(p, v->sp_set, sizeof(double) * H2_SP_COUNT);
    v->mode = i32[0];
    v->last_step_status = i32[1];
    v->t_stop_defined = i32[2];
    v->rmem.jac_valid = i32[3];
    v->rmem.jac_age = i32[4];
    v->rmem.stiff = i32[5];
    v->rmem.stiff_hits = i32[6];
    v->rmem.calm_hits = i32[7];
    v->rmem.dwell = i32[8];
    v->stats.steps = (long)i64[0];
    v->stats.rejected = (long)i64[1];
    v->stats.rhs = (long)i64[2];
    v->stats.jac = (long)i64[3];
    v->stats.lu = (long)i64[4];
    v->stats.explicit_steps = (long)i64[5];
    v->stats.switches = (long)i64[6];
    v->t = f64[0];
    v->t_stop = f64[1];
    v->init_res = f64[2];
    v->rmem.h_next = f64[3];
    v->rmem.h_acc = f64[4];
    v->rmem.err_acc = f64[5];
    /* the LU and every cache are derived data: recompute them */
    S->rw.lu_h = 0.0;
    S->rw.f0_valid = 0;
    S->y_valid = 0;
    S->xdot_valid = 0;
    S->init_valid = (v->mode != H2_MODE_INSTANTIATED && v->mode != H2_MODE_INIT);
}
