/* callgrind client requests and 48 named trampolines cgpart_NN(f) for Python callables:
   callgrind's inclusive cost of cgpart_NN is the cost of f() run through it (plus a constant
   call overhead, measured by a no-op part). Build: see README.md beside this file. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <valgrind/callgrind.h>
static PyObject* cg_start(PyObject* s, PyObject* a){ CALLGRIND_START_INSTRUMENTATION; Py_RETURN_NONE; }
static PyObject* cg_stop(PyObject* s, PyObject* a){ CALLGRIND_STOP_INSTRUMENTATION; Py_RETURN_NONE; }
__attribute__((noinline)) static PyObject* cgpart_00(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_01(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_02(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_03(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_04(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_05(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_06(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_07(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_08(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_09(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_10(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_11(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_12(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_13(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_14(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_15(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_16(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_17(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_18(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_19(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_20(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_21(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_22(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_23(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_24(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_25(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_26(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_27(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_28(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_29(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_30(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_31(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_32(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_33(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_34(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_35(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_36(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_37(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_38(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_39(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_40(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_41(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_42(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_43(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_44(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_45(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_46(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
__attribute__((noinline)) static PyObject* cgpart_47(PyObject* s, PyObject* f){ PyObject* r = PyObject_CallNoArgs(f); __asm__ volatile(""); return r; }
static PyMethodDef M[] = {
{"start", cg_start, METH_NOARGS, ""},
{"stop", cg_stop, METH_NOARGS, ""},
{"part_00", cgpart_00, METH_O, ""},
{"part_01", cgpart_01, METH_O, ""},
{"part_02", cgpart_02, METH_O, ""},
{"part_03", cgpart_03, METH_O, ""},
{"part_04", cgpart_04, METH_O, ""},
{"part_05", cgpart_05, METH_O, ""},
{"part_06", cgpart_06, METH_O, ""},
{"part_07", cgpart_07, METH_O, ""},
{"part_08", cgpart_08, METH_O, ""},
{"part_09", cgpart_09, METH_O, ""},
{"part_10", cgpart_10, METH_O, ""},
{"part_11", cgpart_11, METH_O, ""},
{"part_12", cgpart_12, METH_O, ""},
{"part_13", cgpart_13, METH_O, ""},
{"part_14", cgpart_14, METH_O, ""},
{"part_15", cgpart_15, METH_O, ""},
{"part_16", cgpart_16, METH_O, ""},
{"part_17", cgpart_17, METH_O, ""},
{"part_18", cgpart_18, METH_O, ""},
{"part_19", cgpart_19, METH_O, ""},
{"part_20", cgpart_20, METH_O, ""},
{"part_21", cgpart_21, METH_O, ""},
{"part_22", cgpart_22, METH_O, ""},
{"part_23", cgpart_23, METH_O, ""},
{"part_24", cgpart_24, METH_O, ""},
{"part_25", cgpart_25, METH_O, ""},
{"part_26", cgpart_26, METH_O, ""},
{"part_27", cgpart_27, METH_O, ""},
{"part_28", cgpart_28, METH_O, ""},
{"part_29", cgpart_29, METH_O, ""},
{"part_30", cgpart_30, METH_O, ""},
{"part_31", cgpart_31, METH_O, ""},
{"part_32", cgpart_32, METH_O, ""},
{"part_33", cgpart_33, METH_O, ""},
{"part_34", cgpart_34, METH_O, ""},
{"part_35", cgpart_35, METH_O, ""},
{"part_36", cgpart_36, METH_O, ""},
{"part_37", cgpart_37, METH_O, ""},
{"part_38", cgpart_38, METH_O, ""},
{"part_39", cgpart_39, METH_O, ""},
{"part_40", cgpart_40, METH_O, ""},
{"part_41", cgpart_41, METH_O, ""},
{"part_42", cgpart_42, METH_O, ""},
{"part_43", cgpart_43, METH_O, ""},
{"part_44", cgpart_44, METH_O, ""},
{"part_45", cgpart_45, METH_O, ""},
{"part_46", cgpart_46, METH_O, ""},
{"part_47", cgpart_47, METH_O, ""},
{NULL, NULL, 0, NULL}};
static struct PyModuleDef D = {PyModuleDef_HEAD_INIT, "cgx", NULL, -1, M};
PyMODINIT_FUNC PyInit_cgx(void){ return PyModule_Create(&D); }
