/* python-can Messages built slot by slot, in C: the compiled form of harness/buses/msgslots.py.
 *
 * bind(cls, names) takes the member descriptors of the named __slots__ of cls (each an object slot
 * of cls's layout, writable) and keeps their offsets; make(v0, ..., vn-1) then allocates an
 * instance of cls as object.__new__(cls) does (tp_alloc: zeroed, GC-tracked) and stores each value
 * in its slot, a new reference each.  No __init__ runs, as in the Python reference, which sets the
 * same slots with setattr.  read(msg) gives the values of the bound slots of a message of exactly
 * the bound class, in bind's order, as one tuple (None for any other object, or while a slot is
 * unset): what getattr of each gives, without a generic attribute lookup each.
 * to_bytes(data) and to_bytearray(data) are bytes(data) and bytearray(data), the copy of a bytes or
 * bytearray made directly (anything else is passed to the type, as the call would).
 * tests/test_frames.py compares them with the Python reference slot by slot and counts references.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>

#define MAX_SLOTS 32

static PyTypeObject *bound_type = NULL;
static Py_ssize_t offsets[MAX_SLOTS];
static Py_ssize_t n_slots = 0;

static PyObject *
msgslots_bind(PyObject *module, PyObject *args)
{
    PyObject *cls, *names;
    Py_ssize_t offs[MAX_SLOTS];
    if (!PyArg_ParseTuple(args, "O!O!:bind", &PyType_Type, &cls, &PyTuple_Type, &names)) {
        return NULL;
    }
    Py_ssize_t n = PyTuple_GET_SIZE(names);
    if (n > MAX_SLOTS) {
        PyErr_Format(PyExc_ValueError, "bind: at most %d slots", MAX_SLOTS);
        return NULL;
    }
    PyTypeObject *type = (PyTypeObject *)cls;
    if (type->tp_alloc == NULL || type->tp_itemsize != 0) {
        PyErr_SetString(PyExc_TypeError, "bind: a class of fixed-size instances is needed");
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *name = PyTuple_GET_ITEM(names, i);
        if (!PyUnicode_Check(name)) {
            PyErr_SetString(PyExc_TypeError, "bind: slot names must be str");
            return NULL;
        }
        PyObject *descr = PyObject_GetAttr(cls, name); /* a member descriptor, read off the class */
        if (descr == NULL) {
            return NULL;
        }
        if (Py_TYPE(descr) != &PyMemberDescr_Type) {
            Py_DECREF(descr);
            PyErr_Format(PyExc_TypeError, "bind: %U is not a slot", name);
            return NULL;
        }
        PyMemberDef *member = ((PyMemberDescrObject *)descr)->d_member;
        int ok = member->type == T_OBJECT_EX && !(member->flags & READONLY) && member->offset > 0 &&
                 (size_t)member->offset + sizeof(PyObject *) <= (size_t)type->tp_basicsize &&
                 PyType_IsSubtype(type, ((PyDescrObject *)descr)->d_type);
        Py_DECREF(descr);
        if (!ok) {
            PyErr_Format(PyExc_TypeError, "bind: %U is not a writable object slot of the class", name);
            return NULL;
        }
        offs[i] = member->offset;
    }
    Py_INCREF(cls);
    Py_XSETREF(bound_type, type);
    for (Py_ssize_t i = 0; i < n; i++) {
        offsets[i] = offs[i];
    }
    n_slots = n;
    Py_RETURN_NONE;
}

static PyObject *
msgslots_make(PyObject *module, PyObject *const *args, Py_ssize_t nargs)
{
    if (bound_type == NULL || nargs != n_slots) {
        PyErr_Format(PyExc_TypeError, "make: %zd values for %zd bound slots", nargs, n_slots);
        return NULL;
    }
    PyObject *obj = bound_type->tp_alloc(bound_type, 0);
    if (obj == NULL) {
        return NULL;
    }
    char *base = (char *)obj;
    for (Py_ssize_t i = 0; i < nargs; i++) {
        PyObject *value = args[i];
        Py_INCREF(value);
        *(PyObject **)(base + offsets[i]) = value; /* the slot is NULL: the object is new */
    }
    return obj;
}

static PyObject *
msgslots_read(PyObject *module, PyObject *msg)
{
    if (bound_type == NULL || Py_TYPE(msg) != bound_type) {
        Py_RETURN_NONE; /* a subclass may define its own attributes: the caller reads them itself */
    }
    char *base = (char *)msg;
    for (Py_ssize_t i = 0; i < n_slots; i++) {
        if (*(PyObject **)(base + offsets[i]) == NULL) {
            Py_RETURN_NONE; /* an unset slot: getattr would raise AttributeError */
        }
    }
    PyObject *out = PyTuple_New(n_slots);
    if (out == NULL) {
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n_slots; i++) {
        PyObject *value = *(PyObject **)(base + offsets[i]);
        Py_INCREF(value);
        PyTuple_SET_ITEM(out, i, value);
    }
    return out;
}

static PyObject *
msgslots_to_bytes(PyObject *module, PyObject *data)
{
    if (PyBytes_CheckExact(data)) {
        Py_INCREF(data); /* immutable: bytes(b) is b */
        return data;
    }
    if (PyByteArray_CheckExact(data)) {
        return PyBytes_FromStringAndSize(PyByteArray_AS_STRING(data), PyByteArray_GET_SIZE(data));
    }
    return PyObject_CallOneArg((PyObject *)&PyBytes_Type, data);
}

static PyObject *
msgslots_to_bytearray(PyObject *module, PyObject *data)
{
    if (PyByteArray_CheckExact(data)) {
        return PyByteArray_FromStringAndSize(PyByteArray_AS_STRING(data), PyByteArray_GET_SIZE(data));
    }
    if (PyBytes_CheckExact(data)) {
        return PyByteArray_FromStringAndSize(PyBytes_AS_STRING(data), PyBytes_GET_SIZE(data));
    }
    return PyObject_CallOneArg((PyObject *)&PyByteArray_Type, data);
}

static PyMethodDef msgslots_methods[] = {
    {"bind", msgslots_bind, METH_VARARGS, "bind(cls, names): the slots make() sets, in this order."},
    {"make", (PyCFunction)(void (*)(void))msgslots_make, METH_FASTCALL,
     "make(*values): a new instance of the bound class, each value in its slot; no __init__."},
    {"read", msgslots_read, METH_O,
     "read(obj): the bound slots' values of an instance of exactly the bound class, in order; else None."},
    {"to_bytes", msgslots_to_bytes, METH_O, "to_bytes(data): bytes(data)."},
    {"to_bytearray", msgslots_to_bytearray, METH_O, "to_bytearray(data): bytearray(data), a new buffer."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef msgslots_module = {
    PyModuleDef_HEAD_INIT, "_msgslots", "python-can Messages built slot by slot, in C.", -1, msgslots_methods,
};

PyMODINIT_FUNC
PyInit__msgslots(void)
{
    return PyModule_Create(&msgslots_module);
}
