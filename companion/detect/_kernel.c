/* Optional compiled kernels of companion/detect/stats.py: the integer sums of the block moments
 * and the trapezoid low-pass's running sums (each one's numpy reference is beside it in stats.py,
 * tested equal, bit for bit, in tests/test_detect_kernel.py and tests/test_detect_passes_kernel.py).
 * (A compiled quantiser was tried too: in a replay it was slower than numpy's SIMD passes.)
 *
 * block_sums(y, line) is stats._block_sums_numpy (the reference, kept beside it and tested equal
 * in tests/test_detect_kernel.py) for an int64 array y of shape (C, K, b), any strides: per
 * channel c and block k, y0 = y[c, k, 0], the block's min and max, the shift sh = max(0,
 * bit_length(max |y - y0|) - 20), and with z = (y - y0) >> sh (arithmetic shift) the sums
 * s1 = sum z, s2 = sum z^2 and, if line, sk = sum k z. None when some |y| >= 2^52 (the caller's
 * exact range). The sums are taken modulo 2^64 in unsigned arithmetic and read back as int64,
 * which is what numpy's int64 sums give (they wrap; within the exact range nothing wraps).
 * Plain C against the CPython C API (the buffer protocol, no numpy headers); the GIL is released.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#define EXACT_LIMIT ((int64_t)1 << 52)
enum { O_Y0, O_MIN, O_MAX, O_SH, O_S1, O_S2, O_SK, N_OUT };

static int bit_length(uint64_t v) { return v ? 64 - __builtin_clzll(v) : 0; }

/* 0: done; 1: a value beyond the exact range. */
static int sums_core(const char *base, Py_ssize_t nc, Py_ssize_t nk, Py_ssize_t nb, Py_ssize_t st_c,
                     Py_ssize_t st_k, Py_ssize_t st_b, int line, int64_t **o) {
    for (Py_ssize_t c = 0; c < nc; c++) {
        for (Py_ssize_t k = 0; k < nk; k++) {
            const char *p = base + c * st_c + k * st_k;
            const Py_ssize_t j = c * nk + k;
            int64_t lo = *(const int64_t *)p, hi = lo;
            for (Py_ssize_t i = 1; i < nb; i++) {
                const int64_t v = *(const int64_t *)(p + i * st_b);
                lo = v < lo ? v : lo;
                hi = v > hi ? v : hi;
            }
            if (hi >= EXACT_LIMIT || lo <= -EXACT_LIMIT)
                return 1;
            const int64_t y0 = *(const int64_t *)p;
            const int64_t span = (hi - y0) > (y0 - lo) ? (hi - y0) : (y0 - lo);
            int sh = bit_length((uint64_t)span) - 20;
            sh = sh > 0 ? sh : 0;
            uint64_t s1 = 0, s2 = 0, sk = 0;
            for (Py_ssize_t i = 0; i < nb; i++) {
                const int64_t z = (*(const int64_t *)(p + i * st_b) - y0) >> sh;
                s1 += (uint64_t)z;
                s2 += (uint64_t)z * (uint64_t)z;
                if (line)
                    sk += (uint64_t)i * (uint64_t)z;
            }
            o[O_Y0][j] = y0;
            o[O_MIN][j] = lo;
            o[O_MAX][j] = hi;
            o[O_SH][j] = sh;
            o[O_S1][j] = (int64_t)s1;
            o[O_S2][j] = (int64_t)s2;
            o[O_SK][j] = (int64_t)sk;
        }
    }
    return 0;
}

static PyObject *block_sums(PyObject *self, PyObject *args) {
    PyObject *obj;
    int line;
    if (!PyArg_ParseTuple(args, "Op", &obj, &line))
        return NULL;
    Py_buffer v;
    if (PyObject_GetBuffer(obj, &v, PyBUF_RECORDS_RO) < 0)
        return NULL;
    PyObject *ret = NULL, *outs[N_OUT] = {NULL};
    const char *fmt = v.format ? v.format : "B";
    if (fmt[0] == '<' || fmt[0] == '=' || fmt[0] == '@')
        fmt++;
    if (v.ndim != 3 || v.itemsize != 8 || (strcmp(fmt, "l") != 0 && strcmp(fmt, "q") != 0)) {
        PyErr_SetString(PyExc_ValueError, "block_sums: need an int64 array of shape (C, K, b)");
        goto done;
    }
    const Py_ssize_t nc = v.shape[0], nk = v.shape[1], nb = v.shape[2];
    if (nb < 1 && nc * nk > 0) {
        PyErr_SetString(PyExc_ValueError, "block_sums: empty blocks");
        goto done;
    }
    int64_t *o[N_OUT];
    for (int i = 0; i < N_OUT; i++) {
        outs[i] = PyByteArray_FromStringAndSize(NULL, 8 * nc * nk);
        if (outs[i] == NULL)
            goto done;
        o[i] = (int64_t *)PyByteArray_AS_STRING(outs[i]);
    }
    int beyond;
    Py_BEGIN_ALLOW_THREADS
    beyond = sums_core((const char *)v.buf, nc, nk, nb, v.strides[0], v.strides[1], v.strides[2], line, o);
    Py_END_ALLOW_THREADS
    if (beyond) {
        ret = Py_None;
        Py_INCREF(ret);
        goto done;
    }
    ret = PyTuple_New(N_OUT);
    if (ret == NULL)
        goto done;
    for (int i = 0; i < N_OUT; i++) {
        PyTuple_SET_ITEM(ret, i, outs[i]);
        outs[i] = NULL;
    }
done:
    for (int i = 0; i < N_OUT; i++)
        Py_XDECREF(outs[i]);
    PyBuffer_Release(&v);
    return ret;
}

/* A writable C-contiguous int64 buffer of `size` bytes: 0, or -1 with ValueError (BufferError:
 * read-only or not contiguous). */
static int get_out(PyObject *o, Py_buffer *b, Py_ssize_t size, const char *what) {
    if (PyObject_GetBuffer(o, b, PyBUF_CONTIG | PyBUF_FORMAT) < 0)
        return -1;
    const char *fmt = b->format ? b->format : "B";
    if (fmt[0] == '<' || fmt[0] == '=' || fmt[0] == '@')
        fmt++;
    if (b->len != size || b->itemsize != 8 || (strcmp(fmt, "l") != 0 && strcmp(fmt, "q") != 0)) {
        PyErr_Format(PyExc_ValueError, "%s: the output must be int64 of %zd bytes", what, size);
        PyBuffer_Release(b);
        return -1;
    }
    return 0;
}

/* An int64 buffer of ndim dimensions: 0, or -1 with ValueError set. */
static int need_i64(const Py_buffer *v, int ndim, const char *what) {
    const char *fmt = v->format ? v->format : "B";
    if (fmt[0] == '<' || fmt[0] == '=' || fmt[0] == '@')
        fmt++;
    if (v->ndim != ndim || v->itemsize != 8 || (strcmp(fmt, "l") != 0 && strcmp(fmt, "q") != 0)) {
        PyErr_Format(PyExc_ValueError, "trapezoid: %s must be an int64 array of %d dimensions", what, ndim);
        return -1;
    }
    return 0;
}

/* The trapezoid's recurrence over x = [hist | v] (hist: the last 2M inputs, oldest first):
 * s_k = S + sum_(j<=k) (x_(k+2M) - 2 x_(k+M) + x_k), t_k = T + sum_(j<=k) s_j, in unsigned
 * arithmetic (numpy's int64 wraps the same way; within the detector's range nothing wraps). */
static void trapezoid_core(const char *vb, const Py_ssize_t *vst, Py_ssize_t n, const char *hb,
                           const Py_ssize_t *hst, Py_ssize_t m2, const int64_t *st, int64_t *t, int64_t *st_out) {
    const Py_ssize_t m = m2 / 2;
    for (int c = 0; c < 6; c++) {
        uint64_t s = (uint64_t)st[c], tt = (uint64_t)st[6 + c];
        const char *vc = vb + c * vst[0], *hc = hb + c * hst[0];
#define X(k) ((k) < m2 ? *(const int64_t *)(hc + (k) * hst[1]) : *(const int64_t *)(vc + ((k) - m2) * vst[1]))
        for (Py_ssize_t k = 0; k < n; k++) {
            s += (uint64_t)X(k + m2) - 2 * (uint64_t)X(k + m) + (uint64_t)X(k);
            tt += s;
            t[c * n + k] = (int64_t)tt;
        }
#undef X
        st_out[c] = (int64_t)s;
        st_out[6 + c] = (int64_t)tt;
    }
}

static PyObject *trapezoid(PyObject *self, PyObject *args) {
    PyObject *vo, *ho, *so, *oo;
    if (!PyArg_ParseTuple(args, "OOOO", &vo, &ho, &so, &oo))
        return NULL;
    Py_buffer v, h, s, out;
    int got = 0; /* buffers held: v, h, s, out in that order */
    PyObject *ret = NULL, *st_out = NULL;
    if (PyObject_GetBuffer(vo, &v, PyBUF_RECORDS_RO) < 0)
        goto done;
    got = 1;
    if (PyObject_GetBuffer(ho, &h, PyBUF_RECORDS_RO) < 0)
        goto done;
    got = 2;
    if (PyObject_GetBuffer(so, &s, PyBUF_RECORDS_RO) < 0)
        goto done;
    got = 3;
    if (need_i64(&v, 2, "v") < 0 || need_i64(&h, 2, "hist") < 0 || need_i64(&s, 1, "state") < 0)
        goto done;
    if (v.shape[0] != 6 || h.shape[0] != 6 || h.shape[1] < 2 || h.shape[1] % 2 || s.shape[0] != 12) {
        PyErr_SetString(PyExc_ValueError, "trapezoid: need v (6, n), hist (6, 2M) with M >= 1, state (12,)");
        goto done;
    }
    const Py_ssize_t n = v.shape[1];
    if (get_out(oo, &out, 8 * 6 * n, "trapezoid") < 0)
        goto done;
    got = 4;
    int64_t st[12];
    for (int i = 0; i < 12; i++)
        st[i] = *(const int64_t *)((const char *)s.buf + i * s.strides[0]);
    st_out = PyByteArray_FromStringAndSize(NULL, 8 * 12);
    if (st_out == NULL)
        goto done;
    int64_t *st_new = (int64_t *)PyByteArray_AS_STRING(st_out);
    Py_BEGIN_ALLOW_THREADS
    trapezoid_core((const char *)v.buf, v.strides, n, (const char *)h.buf, h.strides, h.shape[1], st,
                   (int64_t *)out.buf, st_new);
    Py_END_ALLOW_THREADS
    ret = st_out;
    st_out = NULL;
done:
    Py_XDECREF(st_out);
    if (got >= 4)
        PyBuffer_Release(&out);
    if (got >= 3)
        PyBuffer_Release(&s);
    if (got >= 2)
        PyBuffer_Release(&h);
    if (got >= 1)
        PyBuffer_Release(&v);
    return ret;
}

static PyMethodDef methods[] = {
    {"trapezoid", trapezoid, METH_VARARGS,
     "trapezoid(v, hist, state, out) -> state' int64 (12,) as a bytearray; v int64 (6, n), hist int64 "
     "(6, 2M) the last 2M inputs oldest first, state (S, T) int64 (12,); writes t into out, int64 "
     "(6, n) C-contiguous."},
    {"block_sums", block_sums, METH_VARARGS,
     "block_sums(y, line) -> (y0, y_min, y_max, shift, s1, s2, sk) as int64 bytearrays of (C, K), or "
     "None when some |y| >= 2^52; sk is zeros unless line."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernel",
                                    "Compiled per-sample passes of the stationarity detector.", -1, methods};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
