/* Instances of a tuple subclass (a NamedTuple such as dbc.codec.Decoded) built in one call, in C.
 *
 * new(cls, v0, ..., vn-1) is tuple.__new__(cls, (v0, ..., vn-1)) without the argument tuple and the
 * type slot wrapper it goes through: cls's tp_alloc for n items (zeroed, GC-tracked when cls is, as
 * tuple's own subtype constructor has it), each value stored as a new reference.  Built by
 * tools/build_native.py with the compiled modules and used only with them (dbc.codec.make_decoded);
 * tests/test_dbc.py compares it with tuple.__new__ and counts references.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

static PyObject *
ctuple_new(PyObject *module, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs < 1 || !PyType_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError, "new: a tuple subclass first");
        return NULL;
    }
    PyTypeObject *type = (PyTypeObject *)args[0];
    if (!PyType_IsSubtype(type, &PyTuple_Type) || type == &PyTuple_Type || type->tp_alloc == NULL) {
        PyErr_SetString(PyExc_TypeError, "new: a tuple subclass first");
        return NULL;
    }
    Py_ssize_t n = nargs - 1;
    PyObject *obj = type->tp_alloc(type, n);
    if (obj == NULL) {
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *value = args[i + 1];
        Py_INCREF(value);
        PyTuple_SET_ITEM(obj, i, value);
    }
    if (PyType_IS_GC(type) && !PyObject_GC_IsTracked(obj)) {
        PyObject_GC_Track(obj);
    }
    return obj;
}

static PyMethodDef ctuple_methods[] = {
    {"new", (PyCFunction)(void (*)(void))ctuple_new, METH_FASTCALL,
     "new(cls, *values): tuple.__new__(cls, values) for a tuple subclass cls."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef ctuple_module = {
    PyModuleDef_HEAD_INIT, "_ctuple", "Instances of a tuple subclass built in one call, in C.", -1, ctuple_methods,
};

PyMODINIT_FUNC
PyInit__ctuple(void)
{
    return PyModule_Create(&ctuple_module);
}
