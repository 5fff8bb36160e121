/* Shared by the extensions built with NumPy's headers (_tree_dynamics.c, _robust_pid.c): a
 * float64 array argument checked and read in place. Include after numpy/arrayobject.h. */
#ifndef BLINDGRASP_NP_DOUBLES_H
#define BLINDGRASP_NP_DOUBLES_H

/* The data of o, a C-contiguous float64 NumPy array of len entries (writable if asked), or NULL
 * with a TypeError / ValueError naming the argument. */
static double *get_doubles(PyObject *o, npy_intp len, const char *name, int writable) {
    if (!PyArray_Check(o)) {
        PyErr_Format(PyExc_TypeError, "%s: expected a float64 NumPy array", name);
        return NULL;
    }
    PyArrayObject *a = (PyArrayObject *)o;
    if (PyArray_TYPE(a) != NPY_DOUBLE || !PyArray_IS_C_CONTIGUOUS(a) || PyArray_SIZE(a) != len
        || (writable && !PyArray_ISWRITEABLE(a))) {
        PyErr_Format(PyExc_ValueError, "%s: expected a C-contiguous%s float64 array of %zd "
                     "entries", name, writable ? " writable" : "", (Py_ssize_t)len);
        return NULL;
    }
    return (double *)PyArray_DATA(a);
}

#endif
