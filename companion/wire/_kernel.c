/* Optional compiled kernel of companion/wire/reader.py: the frame scan of one buffer.
 *
 * scan() is the same computation as reader._scan_numpy (the reference, kept beside it and tested
 * equal in tests/test_wire_kernel.py): every byte >= 0xFD of buf[lo:n] is a candidate; its header
 * is checked against the dialect's length limits; a complete plausible frame gets the MAVLink
 * X.25 CRC (CRC-16/MCRF4XX, init 0xFFFF, then the message's CRC_EXTRA byte; MAVLink 2 protocol
 * spec, "Checksum"); valid frames are accepted greedily in start order unless their footprint
 * (tlog stamp + frame) overlaps the last accepted one, as a stream parser would. Bad-CRC
 * candidates outside every accepted footprint count as CRC failures.
 *
 * Plain C against the CPython C API (no numpy headers): the outputs are bytearrays that the
 * caller views with numpy.frombuffer. Every read of buf is bounded by n, which is checked
 * against the buffer's length; the GIL is released during the scan so that the tlog reader's
 * background thread overlaps the caller's work.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#define MAGIC_V1 0xFE
#define MAGIC_V2 0xFD
#define HEADER_LEN_V1 6
#define HEADER_LEN_V2 10
#define CRC_LEN 2
#define SIGNATURE_LEN 13
#define IFLAG_SIGNED 0x01
#define N_IDS 65536

/* Dialect tables, set once by configure() (reader.py does it at import). */
static int32_t g_index16[N_IDS];
static int16_t *g_full = NULL;
static int16_t *g_base = NULL;
static uint8_t *g_extra = NULL;
static Py_ssize_t g_ntab = 0; /* entries incl. the sentinel */
static uint16_t g_t[8][256]; /* g_t[k][b]: byte b followed by k zero bytes (slicing-by-8) */
#define MAX_FRAME_LEN (HEADER_LEN_V2 + 255 + CRC_LEN + SIGNATURE_LEN)

static void init_crc_table(void) {
    /* mavlink crc_accumulate: tmp = b ^ (crc & 0xff); tmp ^= tmp << 4 (8 bit);
     * crc = (crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4); everything after the shift of crc
     * depends on (b ^ crc) & 0xff only, hence one table of 256 entries. */
    for (int i = 0; i < 256; i++) {
        uint8_t tmp = (uint8_t)i;
        tmp ^= (uint8_t)(tmp << 4);
        g_t[0][i] = (uint16_t)(((uint16_t)tmp << 8) ^ ((uint16_t)tmp << 3) ^ (uint16_t)(tmp >> 4));
    }
    /* Slicing-by-8 (Kounavis and Berry, "A systematic approach to building high performance
     * software-based CRC generators", 2005): a byte followed by k zeros, for a reflected CRC. */
    for (int k = 1; k < 8; k++)
        for (int i = 0; i < 256; i++)
            g_t[k][i] = (uint16_t)((g_t[k - 1][i] >> 8) ^ g_t[0][g_t[k - 1][i] & 0xFF]);
}

static inline uint16_t crc_bytes(const uint8_t *p, Py_ssize_t len, uint8_t extra) {
    uint16_t crc = 0xFFFF;
    Py_ssize_t k = 0;
    for (; k + 8 <= len; k += 8) {
        crc = (uint16_t)(g_t[7][(p[k] ^ crc) & 0xFF] ^ g_t[6][p[k + 1] ^ (crc >> 8)] ^ g_t[5][p[k + 2]] ^
                         g_t[4][p[k + 3]] ^ g_t[3][p[k + 4]] ^ g_t[2][p[k + 5]] ^ g_t[1][p[k + 6]] ^
                         g_t[0][p[k + 7]]);
    }
    for (; k < len; k++)
        crc = (uint16_t)((crc >> 8) ^ g_t[0][(crc ^ p[k]) & 0xFF]);
    return (uint16_t)((crc >> 8) ^ g_t[0][(crc ^ extra) & 0xFF]);
}

typedef struct {
    void *data;
    Py_ssize_t len, cap, item;
} vec;

static int vec_init(vec *v, Py_ssize_t item, Py_ssize_t cap) {
    v->item = item;
    v->len = 0;
    v->cap = cap > 16 ? cap : 16;
    v->data = PyMem_RawMalloc((size_t)(v->cap * item));
    return v->data != NULL;
}

static int vec_grow(vec *v) {
    if (v->len < v->cap)
        return 1;
    Py_ssize_t cap = v->cap * 2;
    void *d = PyMem_RawRealloc(v->data, (size_t)(cap * v->item));
    if (d == NULL)
        return 0;
    v->data = d;
    v->cap = cap;
    return 1;
}

enum { O_START, O_TIDX, O_PLEN, O_HLEN, O_FLEN, O_SIGNED, O_FS, O_FE, O_BAD, N_VEC };
static const Py_ssize_t ITEM[N_VEC] = {8, 4, 8, 8, 8, 1, 8, 8, 8};

static PyObject *configure(PyObject *self, PyObject *args) {
    Py_buffer idx, full, base, extra;
    if (!PyArg_ParseTuple(args, "y*y*y*y*", &idx, &full, &base, &extra))
        return NULL;
    PyObject *ret = NULL;
    Py_ssize_t ntab = extra.len;
    if (idx.len != (Py_ssize_t)sizeof(g_index16) || full.len != 2 * ntab || base.len != 2 * ntab || ntab < 1) {
        PyErr_SetString(PyExc_ValueError, "configure: need int32[65536] and int16/int16/uint8 tables of one length");
        goto done;
    }
    const int32_t *ip = (const int32_t *)idx.buf;
    for (Py_ssize_t i = 0; i < N_IDS; i++) {
        if (ip[i] < 0 || ip[i] >= ntab) {
            PyErr_SetString(PyExc_ValueError, "configure: index table entry out of range");
            goto done;
        }
    }
    int16_t *f = PyMem_Malloc((size_t)(2 * ntab));
    int16_t *b = PyMem_Malloc((size_t)(2 * ntab));
    uint8_t *e = PyMem_Malloc((size_t)ntab);
    if (!f || !b || !e) {
        PyMem_Free(f);
        PyMem_Free(b);
        PyMem_Free(e);
        PyErr_NoMemory();
        goto done;
    }
    memcpy(g_index16, idx.buf, sizeof(g_index16));
    memcpy(f, full.buf, (size_t)(2 * ntab));
    memcpy(b, base.buf, (size_t)(2 * ntab));
    memcpy(e, extra.buf, (size_t)ntab);
    PyMem_Free(g_full);
    PyMem_Free(g_base);
    PyMem_Free(g_extra);
    g_full = f;
    g_base = b;
    g_extra = e;
    g_ntab = ntab;
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&idx);
    PyBuffer_Release(&full);
    PyBuffer_Release(&base);
    PyBuffer_Release(&extra);
    return ret;
}

/* The scan proper; runs without the GIL. Returns 0 on success, -1 when out of memory. */
static int scan_core(const uint8_t *buf, Py_ssize_t n, Py_ssize_t lo, int64_t last_end, int final,
                     Py_ssize_t stamp, vec *o, Py_ssize_t *resume_out, Py_ssize_t *fail_out) {
    int64_t cur_end = last_end;
    Py_ssize_t resume = n;
    for (Py_ssize_t i = lo; i < n; i++) {
        const uint8_t b0 = buf[i];
        if (b0 < MAGIC_V2)
            continue;
        const int v2 = b0 == MAGIC_V2;
        const Py_ssize_t hl = v2 ? HEADER_LEN_V2 : HEADER_LEN_V1;
        if (i + hl > n) { /* header not all here yet (0xFF counts too, as in the reference) */
            if (!final) {
                resume = i;
                break;
            }
            continue;
        }
        const Py_ssize_t plen = buf[i + 1];
        int32_t t;
        int sig = 0;
        if (v2) {
            const uint8_t incompat = buf[i + 2];
            if (plen < 1 || (incompat & ~IFLAG_SIGNED) != 0 || buf[i + 9] != 0)
                continue;
            t = g_index16[buf[i + 7] | ((unsigned)buf[i + 8] << 8)];
            if (plen > g_full[t])
                continue;
            sig = incompat & IFLAG_SIGNED;
        } else if (b0 == MAGIC_V1) {
            t = g_index16[buf[i + 5]];
            if (plen > g_full[t] || plen < g_base[t])
                continue;
        } else {
            continue; /* 0xFF */
        }
        const Py_ssize_t flen = hl + plen + CRC_LEN + (sig ? SIGNATURE_LEN : 0);
        if (i + flen > n) { /* plausible but cut by the end of the buffer */
            if (!final) {
                resume = i;
                break;
            }
            continue;
        }
        const Py_ssize_t crc_at = i + hl + plen; /* i + hl + plen + 2 <= i + flen <= n */
        const uint16_t crc = crc_bytes(buf + i + 1, hl - 1 + plen, g_extra[t]);
        const uint16_t got = (uint16_t)(buf[crc_at] | ((unsigned)buf[crc_at + 1] << 8));
        if (crc != got) {
            if (!vec_grow(&o[O_BAD]))
                return -1;
            ((int64_t *)o[O_BAD].data)[o[O_BAD].len++] = i;
            continue;
        }
        const int64_t fs = (int64_t)i - stamp, fe = (int64_t)i + flen;
        if (fs < cur_end)
            continue; /* overlaps the last accepted footprint */
        cur_end = fe;
        /* Candidates inside this frame can neither be accepted (they overlap it) nor count as
         * failures (they lie in its footprint): skip them, except near the end of a buffer that
         * continues, where one of them may still be where the next parse resumes. */
        const Py_ssize_t next = (final || fe + MAX_FRAME_LEN <= n) ? (Py_ssize_t)fe : i + 1;
        for (int k = 0; k < O_BAD; k++)
            if (!vec_grow(&o[k]))
                return -1;
        Py_ssize_t m = o[O_START].len;
        ((int64_t *)o[O_START].data)[m] = i;
        ((int32_t *)o[O_TIDX].data)[m] = t;
        ((int64_t *)o[O_PLEN].data)[m] = plen;
        ((int64_t *)o[O_HLEN].data)[m] = hl;
        ((int64_t *)o[O_FLEN].data)[m] = flen;
        ((uint8_t *)o[O_SIGNED].data)[m] = (uint8_t)(sig != 0);
        ((int64_t *)o[O_FS].data)[m] = fs;
        ((int64_t *)o[O_FE].data)[m] = fe;
        for (int k = 0; k < O_BAD; k++)
            o[k].len = m + 1;
        i = next - 1;
    }
    /* CRC failures: bad candidates before last_end or inside an accepted footprint are parts of
     * frames, not failures (both lists ascending: one merge walk). */
    const int64_t *bad = o[O_BAD].data, *afs = o[O_FS].data, *afe = o[O_FE].data;
    Py_ssize_t na = o[O_FS].len, j = 0, fails = 0;
    for (Py_ssize_t k = 0; k < o[O_BAD].len; k++) {
        const int64_t b = bad[k];
        while (j < na && afs[j] <= b)
            j++;
        const int inside = b < last_end || (j > 0 && b < afe[j - 1]);
        fails += !inside;
    }
    *resume_out = resume;
    *fail_out = fails;
    return 0;
}

static PyObject *scan(PyObject *self, PyObject *args) {
    Py_buffer view;
    Py_ssize_t n, lo, stamp;
    long long last_end;
    int final;
    if (!PyArg_ParseTuple(args, "y*nnLpn", &view, &n, &lo, &last_end, &final, &stamp))
        return NULL;
    PyObject *ret = NULL;
    vec o[N_VEC];
    int made = 0;
    if (g_ntab == 0) {
        PyErr_SetString(PyExc_RuntimeError, "scan: configure() was not called");
        goto done;
    }
    if (n < 0 || n > view.len || lo < 0 || stamp < 0) {
        PyErr_SetString(PyExc_ValueError, "scan: need 0 <= n <= len(buf), lo >= 0, stamp >= 0");
        goto done;
    }
    if (lo > n)
        lo = n;
    Py_ssize_t guess = (n - lo) / 64 + 16;
    for (; made < N_VEC; made++) {
        if (!vec_init(&o[made], ITEM[made], made == O_BAD ? 16 : guess)) {
            PyErr_NoMemory();
            goto done;
        }
    }
    Py_ssize_t resume = n, fails = 0;
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = scan_core((const uint8_t *)view.buf, n, lo, (int64_t)last_end, final, stamp, o, &resume, &fails);
    Py_END_ALLOW_THREADS
    if (rc) {
        PyErr_NoMemory();
        goto done;
    }
    ret = PyTuple_New(O_BAD + 2);
    if (ret == NULL)
        goto done;
    for (int k = 0; k < O_BAD; k++) {
        PyObject *b = PyByteArray_FromStringAndSize(o[k].data, o[k].len * o[k].item);
        if (b == NULL) {
            Py_CLEAR(ret);
            goto done;
        }
        PyTuple_SET_ITEM(ret, k, b);
    }
    PyTuple_SET_ITEM(ret, O_BAD, PyLong_FromSsize_t(resume));
    PyTuple_SET_ITEM(ret, O_BAD + 1, PyLong_FromSsize_t(fails));
    if (PyErr_Occurred())
        Py_CLEAR(ret);
done:
    for (int k = 0; k < made; k++)
        PyMem_RawFree(o[k].data);
    PyBuffer_Release(&view);
    return ret;
}

/* decode(): Batch.decode's row gather. For every frame j with tidx[j] == k, in order, one output row
 * of itemsize = full_len + 19 bytes: the payload (zero past its length: MAVLink 2 truncation and v1
 * frames without extensions, as pymavlink pads them), then int64 _pos, int64 _log_usec (the
 * big-endian tlog stamp before the frame, or the arrival time), uint8 _sysid, _compid, _seq. */
static PyObject *decode(PyObject *self, PyObject *args) {
    Py_buffer vb, vt, vs, vh, vp, vo;
    int k;
    Py_ssize_t stamp, full, itemsize;
    long long arrival, base;
    if (!PyArg_ParseTuple(args, "y*y*iy*y*y*nLLnw*", &vb, &vt, &k, &vs, &vh, &vp, &stamp, &arrival, &base, &full,
                          &vo))
        return NULL;
    PyObject *ret = NULL;
    const Py_ssize_t nf = vt.len / 4;
    itemsize = full + 19;
    if (vs.len != 8 * nf || vh.len != 8 * nf || vp.len != 8 * nf || full < 0 || full > 255 || stamp < 0 ||
        vo.len % itemsize != 0) {
        PyErr_SetString(PyExc_ValueError, "decode: inconsistent column lengths");
        goto done;
    }
    const uint8_t *buf = vb.buf;
    const int32_t *tidx = vt.buf;
    const int64_t *st = vs.buf, *hl = vh.buf, *pl = vp.buf;
    uint8_t *out = vo.buf;
    const Py_ssize_t rows = vo.len / itemsize;
    Py_ssize_t r = 0;
    int bad = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t j = 0; j < nf && !bad; j++) {
        if (tidx[j] != k)
            continue;
        const int64_t a = st[j], h = hl[j], p = pl[j];
        if (r >= rows || (h != HEADER_LEN_V1 && h != HEADER_LEN_V2) || p < 0 || p > full || a < stamp ||
            a + h + p > vb.len) {
            bad = 1;
            break;
        }
        uint8_t *row = out + r * itemsize;
        memcpy(row, buf + a + h, (size_t)p);
        memset(row + p, 0, (size_t)(full - p));
        const int64_t pos = a + base;
        uint64_t t = 0;
        if (stamp >= 8) {
            for (int b = 0; b < 8; b++)
                t = (t << 8) | buf[a - 8 + b];
        } else {
            t = (uint64_t)arrival;
        }
        memcpy(row + full, &pos, 8);
        memcpy(row + full + 8, &t, 8);
        const int v1 = h == HEADER_LEN_V1;
        row[full + 16] = buf[a + (v1 ? 3 : 5)];
        row[full + 17] = buf[a + (v1 ? 4 : 6)];
        row[full + 18] = buf[a + (v1 ? 2 : 4)];
        r++;
    }
    Py_END_ALLOW_THREADS
    if (bad || r != rows) {
        PyErr_SetString(PyExc_ValueError, "decode: frame columns do not fit the buffer or the output");
        goto done;
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&vb);
    PyBuffer_Release(&vt);
    PyBuffer_Release(&vs);
    PyBuffer_Release(&vh);
    PyBuffer_Release(&vp);
    PyBuffer_Release(&vo);
    return ret;
}

static PyObject *crc(PyObject *self, PyObject *args) {
    Py_buffer view;
    int extra;
    if (!PyArg_ParseTuple(args, "y*i", &view, &extra))
        return NULL;
    uint16_t c = crc_bytes((const uint8_t *)view.buf, view.len, (uint8_t)extra);
    PyBuffer_Release(&view);
    return PyLong_FromLong(c);
}

static PyMethodDef methods[] = {
    {"configure", configure, METH_VARARGS,
     "configure(index16, full_len, base_len, crc_extra): the dialect tables (int32[65536] of table "
     "indices, then int16, int16, uint8 per index incl. the sentinel)."},
    {"scan", scan, METH_VARARGS,
     "scan(buf, n, lo, last_end, final, stamp) -> (start, table_index, payload_len, header_len, "
     "frame_len, signed, foot_start, foot_end as bytearrays of int64/int32/int64/int64/int64/bool/"
     "int64/int64, resume, crc_failures): reader._scan_numpy's result."},
    {"decode", decode, METH_VARARGS,
     "decode(buf, tidx, k, start, header_len, payload_len, stamp_len, arrival_usec, base, full_len, out): "
     "Batch.decode's rows of table index k written into out (little-endian host)."},
    {"crc", crc, METH_VARARGS, "crc(data, crc_extra) -> MAVLink X.25 CRC of data followed by crc_extra."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernel", "Compiled frame scan of the tlog reader.", -1,
                                    methods};

PyMODINIT_FUNC PyInit__kernel(void) {
    init_crc_table();
    return PyModule_Create(&module);
}
