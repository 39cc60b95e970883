/* Optional compiled kernels of companion/stream: the turn integrator's per-block rotation vectors
 * (its numpy reference, turn._theta_blocks_numpy, is beside it and tested equal bit for bit in
 * tests/test_turn.py) and the ingestion's gyro and accel columns (reference:
 * imu._gyro_acc_columns_numpy, tested equal in tests/test_imu.py).
 *
 * theta_blocks(omega, dt, start, blocks, block) for float64 omega (n, 3), any strides, and float64
 * dt (n,) C-contiguous: per block k < blocks (rows start + k block .. start + k block + block - 1)
 * and axis c, the sum of theta_i = omega_ic dt_i (each product rounded, then added: no fused
 * multiply-add, as numpy's separate multiply and add give it) in row order from 0.0, as the
 * in-order adds of turn.block_sums do. Returns a bytearray of (blocks, 3) float64.
 *
 * columns(rows, offsets, kind, out) for the bytes of n structured rows of itemsize bytes
 * (n = len(out), itemsize = len(rows) / n), six byte offsets (gyro x y z, accel x y z, each inside
 * a row) and kind "f" (little-endian float32) or "h" (little-endian int16): out[i][j] = the field
 * at offsets[j] of row i as a float64 (exact: both convert without rounding). out: float64
 * (n, 6) C-contiguous, written.
 * Plain C against the CPython C API (the buffer protocol, no numpy headers); the GIL is released.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off")
#endif

static void theta_core(const char *w, Py_ssize_t w0, Py_ssize_t w1, const double *dt, Py_ssize_t start,
                       Py_ssize_t blocks, Py_ssize_t block, double *out) {
    for (Py_ssize_t k = 0; k < blocks; k++) {
        double a0 = 0.0, a1 = 0.0, a2 = 0.0;
        const Py_ssize_t i0 = start + k * block;
        for (Py_ssize_t i = i0; i < i0 + block; i++) {
            const char *row = w + i * w0;
            const double d = dt[i];
            const double p0 = *(const double *)row * d;
            const double p1 = *(const double *)(row + w1) * d;
            const double p2 = *(const double *)(row + 2 * w1) * d;
            a0 += p0;
            a1 += p1;
            a2 += p2;
        }
        out[3 * k] = a0;
        out[3 * k + 1] = a1;
        out[3 * k + 2] = a2;
    }
}

/* A float64 buffer of ndim dimensions: 0, or -1 with ValueError set. */
static int need_f64(const Py_buffer *v, int ndim, const char *what) {
    const char *fmt = v->format ? v->format : "B";
    if (fmt[0] == '<' || fmt[0] == '=' || fmt[0] == '@')
        fmt++;
    if (v->ndim != ndim || v->itemsize != 8 || strcmp(fmt, "d") != 0) {
        PyErr_Format(PyExc_ValueError, "theta_blocks: %s must be a float64 array of %d dimensions", what, ndim);
        return -1;
    }
    return 0;
}

static PyObject *theta_blocks(PyObject *self, PyObject *args) {
    PyObject *wo, *dto;
    Py_ssize_t start, blocks, block;
    if (!PyArg_ParseTuple(args, "OOnnn", &wo, &dto, &start, &blocks, &block))
        return NULL;
    Py_buffer w, dt;
    int got = 0; /* buffers held: w, dt in that order */
    PyObject *ret = NULL;
    if (PyObject_GetBuffer(wo, &w, PyBUF_RECORDS_RO) < 0)
        goto done;
    got = 1;
    if (PyObject_GetBuffer(dto, &dt, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        goto done;
    got = 2;
    if (need_f64(&w, 2, "omega") < 0 || need_f64(&dt, 1, "dt") < 0)
        goto done;
    const Py_ssize_t n = w.shape[0];
    if (w.shape[1] != 3 || dt.shape[0] != n || block < 1 || blocks < 0 || start < 0 ||
        start > n || blocks > (n - start) / block) {
        PyErr_SetString(PyExc_ValueError, "theta_blocks: need omega (n, 3), dt (n,), block >= 1 and "
                                          "0 <= start, start + blocks block <= n");
        goto done;
    }
    ret = PyByteArray_FromStringAndSize(NULL, (Py_ssize_t)sizeof(double) * 3 * blocks);
    if (ret == NULL)
        goto done;
    double *out = (double *)PyByteArray_AS_STRING(ret);
    Py_BEGIN_ALLOW_THREADS
    theta_core((const char *)w.buf, w.strides[0], w.strides[1], (const double *)dt.buf, start, blocks,
               block, out);
    Py_END_ALLOW_THREADS
done:
    if (got >= 2)
        PyBuffer_Release(&dt);
    if (got >= 1)
        PyBuffer_Release(&w);
    return ret;
}

static void columns_core(const unsigned char *rows, Py_ssize_t n, Py_ssize_t itemsize, const Py_ssize_t *off,
                         int is_float, double *out) {
    for (Py_ssize_t i = 0; i < n; i++) {
        const unsigned char *row = rows + i * itemsize;
        double *o = out + 6 * i;
        for (int j = 0; j < 6; j++) {
            const unsigned char *p = row + off[j];
            if (is_float) {
                uint32_t u = (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
                float v;
                memcpy(&v, &u, sizeof v);
                o[j] = (double)v;
            } else {
                o[j] = (double)(int16_t)(uint16_t)((uint16_t)p[0] | (uint16_t)p[1] << 8);
            }
        }
    }
}

static PyObject *columns(PyObject *self, PyObject *args) {
    PyObject *ro, *oo;
    Py_ssize_t off[6];
    const char *kind;
    if (!PyArg_ParseTuple(args, "O(nnnnnn)sO", &ro, &off[0], &off[1], &off[2], &off[3], &off[4], &off[5], &kind,
                          &oo))
        return NULL;
    const int is_float = strcmp(kind, "f") == 0;
    if (!is_float && strcmp(kind, "h") != 0) {
        PyErr_SetString(PyExc_ValueError, "columns: kind must be \"f\" (float32) or \"h\" (int16)");
        return NULL;
    }
    Py_buffer r, out;
    int got = 0; /* buffers held: r, out in that order */
    PyObject *ret = NULL;
    if (PyObject_GetBuffer(ro, &r, PyBUF_C_CONTIGUOUS) < 0)
        goto done;
    got = 1;
    if (PyObject_GetBuffer(oo, &out, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0)
        goto done;
    got = 2;
    if (need_f64(&out, 2, "out") < 0)
        goto done;
    const Py_ssize_t n = out.shape[0], width = is_float ? 4 : 2;
    const Py_ssize_t itemsize = n ? r.len / n : 0;
    int ok = out.shape[1] == 6 && (n == 0 || (r.len % n == 0 && itemsize > 0));
    for (int j = 0; ok && j < 6; j++)
        ok = off[j] >= 0 && off[j] + width <= itemsize;
    if (!ok && n > 0) {
        PyErr_SetString(PyExc_ValueError, "columns: need out (n, 6), rows of n whole records and every "
                                          "field inside a record");
        goto done;
    }
    Py_BEGIN_ALLOW_THREADS
    if (n > 0)
        columns_core((const unsigned char *)r.buf, n, itemsize, off, is_float, (double *)out.buf);
    Py_END_ALLOW_THREADS
    ret = Py_None;
    Py_INCREF(ret);
done:
    if (got >= 2)
        PyBuffer_Release(&out);
    if (got >= 1)
        PyBuffer_Release(&r);
    return ret;
}

static PyMethodDef methods[] = {
    {"columns", columns, METH_VARARGS,
     "columns(rows, offsets, kind, out) -> None: out (n, 6) float64 gets the six fields at the byte "
     "offsets of each of the n records in rows (kind \"f\" float32 or \"h\" int16, little-endian)."},
    {"theta_blocks", theta_blocks, METH_VARARGS,
     "theta_blocks(omega, dt, start, blocks, block) -> bytearray of (blocks, 3) float64: per block of "
     "`block` rows from row start, the in-order sums from 0.0 of omega * dt (omega (n, 3) float64, any "
     "strides; dt (n,) float64)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernel",
                                    "Compiled passes of the IMU ingestion and the turn integrator.", -1, methods};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
