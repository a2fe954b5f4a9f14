/*
 * The CDR bytes of a diagnostic_msgs/DiagnosticArray, written in C
 * (msgs_util.diagnostics.serialize_diagnostic_array is the Python side).
 *
 * Why by hand, and why in C: at every second of roll the error estimator (live, and the
 * offline replay) publishes one DiagnosticArray of 8 statuses with 57 KeyValues each, 456
 * key/value strings, most values floats formatted with 9 significant digits. The Python
 * encoder it replaces (a loop over the pairs: the key's CDR string from a cache,
 * f'{v:.9g}', UTF-8, the length and the padding of each string) took 300-320 us of CPU a
 * message, and its cdr_key_values was the function with the most time of its own in the
 * replay's profile; rclpy's serialize_message of the same message, already built as an
 * rclpy object, takes 340 us (720 us with building it), and the other serializers
 * (rosbags') also take message objects. This encoder writes the same bytes in one pass in 25-32 us, about 10 times
 * faster: for half an hour of roll replayed with the four instruments, 0.58 s -> 0.06 s,
 * the replay's whole encode step 1.1 s -> 0.5-0.6 s of CPU (benchmarks/bench_replay.py,
 * which prints the ratio against the Python encoder, kept as the tests' reference in
 * tests/diagnostics_cases.py, on the estimator's own array of the same run). About half
 * of what remains is CPython's float formatting itself.
 *
 * The text of a value is msgs_util.diagnostics.value_text's: an exact float is formatted
 * here by CPython's own PyOS_double_to_string(v, 'g', 9, 0) -- what f'{v:.9g}' calls --
 * and every NaN is 'nan'; an exact int is its decimal digits, an exact str itself; any
 * other value (bool, None, numpy scalars, subclasses) is passed to value_text, the
 * callable given. Keys are str(key) unless exact str. Strings are UTF-8 with the strict
 * error handler (a lone surrogate raises UnicodeEncodeError, as str.encode('utf-8')
 * does); a text that is not an exact str goes through its own encode('utf-8').
 *
 * The format is plain little-endian CDR (XCDR1), as msgs_util.cdr describes: offsets
 * count from the end of the 4-byte encapsulation header, a string is a uint32 length
 * (with the NUL) aligned to 4, its bytes and a NUL, a sequence a uint32 count aligned to
 * 4; padding bytes are zero; the message ends with its last string.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>
#include <string.h>

/* ------------------------------------------------------------------------------------ */
/* A growing byte buffer                                                                */
/* ------------------------------------------------------------------------------------ */
typedef struct {
    char *data;
    Py_ssize_t len, cap;
    char local[16384]; /* the estimator's array is about 14.5 kB: no allocation */
} buffer_t;

static void buf_init(buffer_t *b)
{
    b->data = b->local;
    b->len = 0;
    b->cap = (Py_ssize_t)sizeof(b->local);
}

static void buf_free(buffer_t *b)
{
    if (b->data != b->local)
        PyMem_Free(b->data);
}

static int buf_reserve(buffer_t *b, Py_ssize_t extra)
{
    if (extra > PY_SSIZE_T_MAX - b->len) {
        PyErr_NoMemory();
        return -1;
    }
    Py_ssize_t need = b->len + extra;
    if (need <= b->cap)
        return 0;
    Py_ssize_t cap = b->cap;
    while (cap < need)
        cap = cap > PY_SSIZE_T_MAX / 2 ? need : 2 * cap;
    char *p;
    if (b->data == b->local) {
        p = PyMem_Malloc((size_t)cap);
        if (p != NULL)
            memcpy(p, b->local, (size_t)b->len);
    } else {
        p = PyMem_Realloc(b->data, (size_t)cap);
    }
    if (p == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    b->data = p;
    b->cap = cap;
    return 0;
}

static void put_u32(char *p, uint32_t v)
{
    p[0] = (char)(v & 0xFF);
    p[1] = (char)((v >> 8) & 0xFF);
    p[2] = (char)((v >> 16) & 0xFF);
    p[3] = (char)((v >> 24) & 0xFF);
}

/* Zeros up to the next CDR offset that is a multiple of 4 (the 4 header bytes are not
 * counted, and are 4 long: a multiple of 4 of the buffer's length is one of the offset). */
static int put_align4_u32(buffer_t *b, uint32_t v)
{
    Py_ssize_t pad = (-b->len) & 3;
    if (buf_reserve(b, pad + 4) < 0)
        return -1;
    memset(b->data + b->len, 0, (size_t)pad);
    put_u32(b->data + b->len + pad, v);
    b->len += pad + 4;
    return 0;
}

static int put_string(buffer_t *b, const char *s, Py_ssize_t n)
{
    if (n >= (Py_ssize_t)UINT32_MAX) {
        PyErr_SetString(PyExc_OverflowError, "a CDR string is at most 2**32 - 2 bytes");
        return -1;
    }
    if (put_align4_u32(b, (uint32_t)(n + 1)) < 0 || buf_reserve(b, n + 1) < 0)
        return -1;
    memcpy(b->data + b->len, s, (size_t)n);
    b->data[b->len + n] = '\0';
    b->len += n + 1;
    return 0;
}

/* ------------------------------------------------------------------------------------ */
/* Texts                                                                                */
/* ------------------------------------------------------------------------------------ */
static PyObject *s_encode, *s_utf8, *s_level, *s_name, *s_message, *s_hardware_id,
    *s_values, *s_items;

/* The CDR string of the text object t: an exact str directly, anything else through its
 * encode('utf-8'), which must give bytes (what "t.encode('utf-8')" does in Python). */
static int put_text(buffer_t *b, PyObject *t)
{
    if (PyUnicode_CheckExact(t)) {
        Py_ssize_t n;
        const char *s = PyUnicode_AsUTF8AndSize(t, &n);
        return s == NULL ? -1 : put_string(b, s, n);
    }
    PyObject *raw = PyObject_CallMethodOneArg(t, s_encode, s_utf8);
    if (raw == NULL)
        return -1;
    int rc;
    if (!PyBytes_Check(raw)) {
        PyErr_Format(PyExc_TypeError, "%.100s.encode('utf-8') should give bytes, not %.100s",
                     Py_TYPE(t)->tp_name, Py_TYPE(raw)->tp_name);
        rc = -1;
    } else {
        rc = put_string(b, PyBytes_AS_STRING(raw), PyBytes_GET_SIZE(raw));
    }
    Py_DECREF(raw);
    return rc;
}

/* put_text of a new reference t (NULL: the error of the call that made it), released. */
static int put_new_text(buffer_t *b, PyObject *t)
{
    if (t == NULL)
        return -1;
    int rc = put_text(b, t);
    Py_DECREF(t);
    return rc;
}

/* str(key) unless the key is an exact str. */
static int put_key(buffer_t *b, PyObject *key)
{
    if (PyUnicode_CheckExact(key))
        return put_text(b, key);
    return put_new_text(b, PyObject_Str(key));
}

/* value_text(value): see the file's notes. */
static int put_value(buffer_t *b, PyObject *value, PyObject *value_text)
{
    if (PyFloat_CheckExact(value)) {
        double v = PyFloat_AS_DOUBLE(value);
        if (isnan(v))
            return put_string(b, "nan", 3);
        char *s = PyOS_double_to_string(v, 'g', 9, 0, NULL);
        if (s == NULL)
            return -1;
        int rc = put_string(b, s, (Py_ssize_t)strlen(s));
        PyMem_Free(s);
        return rc;
    }
    if (PyUnicode_CheckExact(value))
        return put_text(b, value);
    if (PyLong_CheckExact(value)) {
        int overflow;
        long long v = PyLong_AsLongLongAndOverflow(value, &overflow);
        if (v == -1 && PyErr_Occurred())
            return -1;
        if (!overflow) {
            char digits[24], *p = digits + sizeof(digits);
            unsigned long long u = v < 0 ? 0ULL - (unsigned long long)v : (unsigned long long)v;
            do {
                *--p = (char)('0' + u % 10);
                u /= 10;
            } while (u);
            if (v < 0)
                *--p = '-';
            return put_string(b, p, digits + sizeof(digits) - p);
        }
    }
    PyObject *t = PyObject_CallOneArg(value_text, value);
    if (t == NULL)
        return -1;
    int rc = put_text(b, t);
    Py_DECREF(t);
    return rc;
}

/* One key, value pair (new references held by the caller, so that a value_text that
 * changes the dictionary cannot free them). */
static int put_pair(buffer_t *b, PyObject *key, PyObject *value, PyObject *value_text)
{
    return put_key(b, key) < 0 || put_value(b, value, value_text) < 0 ? -1 : 0;
}

static int put_values(buffer_t *b, PyObject *values, PyObject *value_text)
{
    if (PyDict_CheckExact(values)) {
        Py_ssize_t n = PyDict_GET_SIZE(values), pos = 0;
        PyObject *key, *value;
        if (n > (Py_ssize_t)UINT32_MAX) {
            PyErr_SetString(PyExc_OverflowError, "too many values for a CDR sequence");
            return -1;
        }
        if (put_align4_u32(b, (uint32_t)n) < 0)
            return -1;
        while (PyDict_Next(values, &pos, &key, &value)) {
            Py_INCREF(key);
            Py_INCREF(value);
            int rc = put_pair(b, key, value, value_text);
            Py_DECREF(key);
            Py_DECREF(value);
            if (rc < 0)
                return -1;
            if (PyDict_GET_SIZE(values) != n) {
                PyErr_SetString(PyExc_RuntimeError, "dictionary changed size during iteration");
                return -1;
            }
        }
        return 0;
    }
    /* any other mapping: len(values), then values.items(), as the Python encoder did */
    Py_ssize_t n = PyObject_Size(values);
    if (n < 0)
        return -1;
    if (n > (Py_ssize_t)UINT32_MAX) {
        PyErr_SetString(PyExc_OverflowError, "too many values for a CDR sequence");
        return -1;
    }
    if (put_align4_u32(b, (uint32_t)n) < 0)
        return -1;
    PyObject *items = PyObject_CallMethodNoArgs(values, s_items);
    if (items == NULL)
        return -1;
    PyObject *it = PyObject_GetIter(items);
    Py_DECREF(items);
    if (it == NULL)
        return -1;
    PyObject *item;
    int rc = 0;
    while (rc == 0 && (item = PyIter_Next(it)) != NULL) {
        PyObject *pair = PySequence_Tuple(item);
        Py_DECREF(item);
        if (pair == NULL) {
            rc = -1;
        } else if (PyTuple_GET_SIZE(pair) != 2) {
            PyErr_Format(PyExc_ValueError,
                         "an item of values.items() should be a (key, value) pair, got %zd "
                         "elements", PyTuple_GET_SIZE(pair));
            rc = -1;
        } else {
            rc = put_pair(b, PyTuple_GET_ITEM(pair, 0), PyTuple_GET_ITEM(pair, 1), value_text);
        }
        Py_XDECREF(pair);
    }
    Py_DECREF(it);
    return rc < 0 || PyErr_Occurred() ? -1 : 0;
}

/* DiagnosticStatus.level: an integer (operator.index) of OK 0, WARN 1, ERROR 2, STALE 3. */
static int level_of(PyObject *status, unsigned char *out)
{
    PyObject *level = PyObject_GetAttr(status, s_level);
    if (level == NULL)
        return -1;
    PyObject *index = PyNumber_Index(level);
    if (index == NULL) {
        PyErr_Format(PyExc_TypeError,
                     "a status level should be an integer (OK 0, WARN 1, ERROR 2, STALE 3), "
                     "got %.100s", Py_TYPE(level)->tp_name);
        Py_DECREF(level);
        return -1;
    }
    int overflow;
    long v = PyLong_AsLongAndOverflow(index, &overflow);
    Py_DECREF(index);
    if (v == -1 && PyErr_Occurred()) {
        Py_DECREF(level);
        return -1;
    }
    if (overflow || v < 0 || v > 3) {
        PyErr_Format(PyExc_ValueError,
                     "a status level should be OK 0, WARN 1, ERROR 2 or STALE 3, got %R",
                     level);
        Py_DECREF(level);
        return -1;
    }
    Py_DECREF(level);
    *out = (unsigned char)v;
    return 0;
}

static int put_attr_text(buffer_t *b, PyObject *status, PyObject *name)
{
    return put_new_text(b, PyObject_GetAttr(status, name));
}

static int put_status(buffer_t *b, PyObject *status, PyObject *value_text)
{
    unsigned char level;
    if (level_of(status, &level) < 0 || buf_reserve(b, 1) < 0)
        return -1;
    b->data[b->len++] = (char)level;
    if (put_attr_text(b, status, s_name) < 0 || put_attr_text(b, status, s_message) < 0
        || put_attr_text(b, status, s_hardware_id) < 0)
        return -1;
    PyObject *values = PyObject_GetAttr(status, s_values);
    if (values == NULL)
        return -1;
    int rc = put_values(b, values, value_text);
    Py_DECREF(values);
    return rc;
}

PyDoc_STRVAR(diagnostic_array_doc,
"diagnostic_array(stamp, frame_id, statuses, value_text, /)\n"
"--\n\n"
"The CDR bytes of a diagnostic_msgs/DiagnosticArray.\n\n"
"stamp is the 8 bytes of the header's stamp (int32 sec, uint32 nanosec, little-endian);\n"
"frame_id a str; statuses an iterable of objects with the attributes level, name,\n"
"message, hardware_id and values (a {key: value} mapping); value_text the text of a\n"
"value that is not an exact float, int or str. Called by\n"
"msgs_util.diagnostics.serialize_diagnostic_array.");

static PyObject *py_diagnostic_array(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 4) {
        PyErr_Format(PyExc_TypeError, "diagnostic_array takes 4 arguments, got %zd", nargs);
        return NULL;
    }
    PyObject *stamp = args[0], *frame_id = args[1], *value_text = args[3];
    if (!PyBytes_Check(stamp) || PyBytes_GET_SIZE(stamp) != 8) {
        PyErr_SetString(PyExc_TypeError, "stamp should be 8 bytes (int32 sec, uint32 nanosec)");
        return NULL;
    }
    if (!PyCallable_Check(value_text)) {
        PyErr_SetString(PyExc_TypeError, "value_text should be callable");
        return NULL;
    }
    PyObject *statuses = PySequence_List(args[2]); /* a copy: callbacks cannot change it */
    if (statuses == NULL)
        return NULL;
    buffer_t buf, *b = &buf;
    buf_init(b);
    PyObject *result = NULL;
    memcpy(b->data, "\x00\x01\x00\x00", 4); /* little-endian plain CDR */
    memcpy(b->data + 4, PyBytes_AS_STRING(stamp), 8);
    b->len = 12;
    Py_ssize_t n = PyList_GET_SIZE(statuses);
    if (put_text(b, frame_id) < 0)
        goto done;
    if (n > (Py_ssize_t)UINT32_MAX) {
        PyErr_SetString(PyExc_OverflowError, "too many statuses for a CDR sequence");
        goto done;
    }
    if (put_align4_u32(b, (uint32_t)n) < 0)
        goto done;
    for (Py_ssize_t i = 0; i < n; i++) {
        if (put_status(b, PyList_GET_ITEM(statuses, i), value_text) < 0)
            goto done;
    }
    result = PyBytes_FromStringAndSize(b->data, b->len);
done:
    buf_free(b);
    Py_DECREF(statuses);
    return result;
}

static PyMethodDef methods[] = {
    {"diagnostic_array", (PyCFunction)(void (*)(void))py_diagnostic_array, METH_FASTCALL,
     diagnostic_array_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_cdr",
    "The CDR bytes of diagnostic_msgs/DiagnosticArray in one compiled pass "
    "(msgs_util.diagnostics.serialize_diagnostic_array).", -1, methods,
};

PyMODINIT_FUNC PyInit__cdr(void)
{
    struct {
        PyObject **slot;
        const char *text;
    } names[] = {
        {&s_encode, "encode"},   {&s_utf8, "utf-8"},         {&s_level, "level"},
        {&s_name, "name"},       {&s_message, "message"},    {&s_hardware_id, "hardware_id"},
        {&s_values, "values"},   {&s_items, "items"},
    };
    for (size_t i = 0; i < sizeof(names) / sizeof(names[0]); i++) {
        if (*names[i].slot == NULL && (*names[i].slot = PyUnicode_InternFromString(names[i].text)) == NULL)
            return NULL;
    }
    return PyModule_Create(&module);
}
