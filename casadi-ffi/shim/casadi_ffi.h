/*
 * casadi_ffi.h: a flat C ABI over CasADi's C++ API, for Rust (bindgen) and any other C caller.
 *
 * Conventions
 * - Every object is an opaque handle created by a function of this header and released by the
 *   matching *_free. Handles are never shared between threads by the Rust side.
 * - Every fallible function returns an int status: CFFI_OK (0) or CFFI_ERR (1). On CFFI_ERR the
 *   message (CasADi's exception text) is available from cffi_last_error() on the same thread until
 *   the next failing call. No C++ exception ever crosses this boundary.
 * - Matrices are passed as dense column-major arrays or as nonzero arrays (CCS order); sizes are
 *   int64_t. Strings returned through char** are malloc'ed and released with cffi_string_free.
 * - The SX and MX families have the same functions, with prefixes cffi_sx_ and cffi_mx_.
 */
#ifndef CASADI_FFI_H
#define CASADI_FFI_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define CFFI_OK 0
#define CFFI_ERR 1

/* Unary operation codes (cffi_sx_unary / cffi_mx_unary). */
#define CFFI_NEG 0
#define CFFI_EXP 1
#define CFFI_LOG 2
#define CFFI_SQRT 3
#define CFFI_SIN 4
#define CFFI_COS 5
#define CFFI_TAN 6
#define CFFI_TANH 7
#define CFFI_ABS 8
#define CFFI_SIGN 9
#define CFFI_TRANSPOSE 10
#define CFFI_SUM 11 /* sum of all elements -> 1x1 */
#define CFFI_SQ 12
#define CFFI_FLOOR 13
#define CFFI_ERF 14
#define CFFI_NOT 15
#define CFFI_NORM2 16 /* Euclidean norm of all elements -> 1x1 */

/* Binary operation codes (cffi_sx_binary / cffi_mx_binary). */
#define CFFI_ADD 0
#define CFFI_SUB 1
#define CFFI_MUL 2 /* elementwise */
#define CFFI_DIV 3 /* elementwise */
#define CFFI_POW 4 /* elementwise */
#define CFFI_MTIMES 5
#define CFFI_FMIN 6
#define CFFI_FMAX 7
#define CFFI_LT 8
#define CFFI_LE 9
#define CFFI_GT 10
#define CFFI_GE 11
#define CFFI_EQ 12
#define CFFI_NE 13
#define CFFI_ATAN2 14
#define CFFI_DOT 15
#define CFFI_AND 16
#define CFFI_OR 17

typedef struct cffi_sx cffi_sx;
typedef struct cffi_mx cffi_mx;
typedef struct cffi_function cffi_function;
typedef struct cffi_dict cffi_dict;

/* ---- errors, strings, version ---- */
const char *cffi_last_error(void);
void cffi_string_free(char *s);
const char *cffi_casadi_version(void);         /* the headers' version (build time) */
const char *cffi_casadi_runtime_version(void); /* the loaded libcasadi's (run time) */

/* ---- option dictionaries ---- */
cffi_dict *cffi_dict_new(void);
void cffi_dict_free(cffi_dict *d);
int cffi_dict_set_bool(cffi_dict *d, const char *key, int value);
int cffi_dict_set_int(cffi_dict *d, const char *key, int64_t value);
int cffi_dict_set_double(cffi_dict *d, const char *key, double value);
int cffi_dict_set_string(cffi_dict *d, const char *key, const char *value);
int cffi_dict_set_dict(cffi_dict *d, const char *key, const cffi_dict *value);
int cffi_dict_set_double_vector(cffi_dict *d, const char *key, const double *values, size_t n);
/* A boolean vector option (e.g. fatrop's "equality"); nonzero is true. */
int cffi_dict_set_int_vector(cffi_dict *d, const char *key, const int64_t *values, size_t n);
int cffi_dict_set_bool_vector(cffi_dict *d, const char *key, const int *values, size_t n);
int cffi_dict_set_string_vector(cffi_dict *d, const char *key, const char *const *values,
                                size_t n);

/* ---- symbolic expressions: one block per family ---- */
#define CFFI_DECLARE_EXPR(T, P)                                                                  \
  int P##_sym(const char *name, int64_t rows, int64_t cols, T **out);                          \
  int P##_from_dense(const double *data, int64_t rows, int64_t cols, T **out);                 \
  int P##_from_dense_sparse(const double *data, int64_t rows, int64_t cols, T **out);          \
  int P##_zeros(int64_t rows, int64_t cols, T **out);                                          \
  int P##_clone(const T *a, T **out);                                                          \
  void P##_free(T *a);                                                                         \
  int P##_size(const T *a, int64_t *rows, int64_t *cols, int64_t *nnz);                        \
  int P##_sparsity(const T *a, int64_t *colind, int64_t *row);                                 \
  int P##_unary(int op, const T *a, T **out);                                                  \
  int P##_binary(int op, const T *a, const T *b, T **out);                                     \
  int P##_if_else(const T *cond, const T *if_true, const T *if_false, T **out);                \
  int P##_vertcat(const T *const *parts, size_t n, T **out);                                   \
  int P##_horzcat(const T *const *parts, size_t n, T **out);                                   \
  int P##_block(const T *a, int64_t r0, int64_t r1, int64_t c0, int64_t c1, T **out);          \
  int P##_nz(const T *a, const int64_t *idx, size_t n, T **out);                               \
  int P##_reshape(const T *a, int64_t rows, int64_t cols, T **out);                            \
  int P##_jacobian(const T *f, const T *x, T **out);                                           \
  int P##_gradient(const T *f, const T *x, T **out);                                           \
  int P##_hessian(const T *f, const T *x, T **out);                                            \
  int P##_substitute(const T *ex, const T *v, const T *vdef, T **out);                         \
  int P##_is_symbolic(const T *a, int *out);                                                   \
  int P##_depends_on(const T *f, const T *x, int *out);                                        \
  int P##_eval_constant(const T *a, double *dense_out);                                        \
  int P##_repr(const T *a, char **out);                                                        \
  int P##_function(const char *name, const T *const *inputs, const char *const *input_names,   \
                   size_t n_in, const T *const *outputs, const char *const *output_names,      \
                   size_t n_out, const cffi_dict *opts, cffi_function **out);                  \
  int P##_call(const cffi_function *f, const T *const *args, size_t n_args, T **outs,          \
               size_t n_outs);                                                                 \
  int P##_nlpsol(const char *name, const char *solver, const T *x, const T *f, const T *g,     \
                 const T *p, const cffi_dict *opts, cffi_function **out);                     \
  int P##_qpsol(const char *name, const char *solver, const T *x, const T *f, const T *g,      \
                const T *p, const cffi_dict *opts, cffi_function **out);

CFFI_DECLARE_EXPR(cffi_sx, cffi_sx)
CFFI_DECLARE_EXPR(cffi_mx, cffi_mx)

/* ODE integrator over SX: dx/dt = ode(x, p), outputs x at every time of tout (CasADi
 * integrator(name, plugin, {x, p, ode}, t0, tout, opts); inputs x0, p; output xf (nx x nt)). */
int cffi_sx_integrator(const char *name, const char *plugin, const cffi_sx *x, const cffi_sx *p,
                       const cffi_sx *ode, double t0, const double *tout, size_t n_tout,
                       const cffi_dict *opts, cffi_function **out);

/* ---- functions ---- */
void cffi_function_free(cffi_function *f);
int cffi_function_clone(const cffi_function *f, cffi_function **out);
int cffi_function_n_in(const cffi_function *f, int64_t *out);
int cffi_function_n_out(const cffi_function *f, int64_t *out);
int cffi_function_name(const cffi_function *f, char **out);
int cffi_function_name_in(const cffi_function *f, int64_t i, char **out);
int cffi_function_name_out(const cffi_function *f, int64_t i, char **out);
int cffi_function_size_in(const cffi_function *f, int64_t i, int64_t *rows, int64_t *cols,
                          int64_t *nnz);
int cffi_function_size_out(const cffi_function *f, int64_t i, int64_t *rows, int64_t *cols,
                           int64_t *nnz);
int cffi_function_sparsity_in(const cffi_function *f, int64_t i, int64_t *colind, int64_t *row);
int cffi_function_sparsity_out(const cffi_function *f, int64_t i, int64_t *colind, int64_t *row);
/* Numerical evaluation on nonzeros; a NULL argument means all zeros, a NULL result is skipped. */
int cffi_function_eval(const cffi_function *f, const double *const *args, size_t n_args,
                       double *const *res, size_t n_res);
int cffi_function_jacobian(const cffi_function *f, cffi_function **out);
int cffi_function_expand(const cffi_function *f, cffi_function **out);
int cffi_function_map(const cffi_function *f, int64_t n, const char *parallelization,
                      cffi_function **out);
int cffi_function_save(const cffi_function *f, const char *path);
int cffi_function_load(const char *path, cffi_function **out);
/* The C code of an nlpsol's oracle and derivative functions (as generate_dependencies). */
int cffi_nlpsol_codegen(const cffi_function *solver, const char *name, char **out);
/* The C code of n functions in one file (CodeGenerator::add for each, then dump). */
int cffi_function_codegen(const cffi_function *const *fs, size_t n, const char *name, char **out);
/* external(name, library): a function loaded from a compiled library. */
int cffi_external(const char *name, const char *library, cffi_function **out);
/* nlpsol(name, solver, library, opts): the NLP functions loaded from a compiled library. */
int cffi_nlpsol_library(const char *name, const char *solver, const char *library,
                        const cffi_dict *opts, cffi_function **out);
/* conic(name, solver, {h: H, a: A}, opts): a QP solver on given sparsities (CCS, colind of length
 * cols + 1), H n x n (both triangles), A m x n. No symbolic derivatives are taken: the
 * Function's inputs are conic's (h, g, a, lba, uba, lbx, ubx, x0, lam_x0, lam_a0, q, p) and its
 * outputs (x, cost, lam_a, lam_x). */
int cffi_conic(const char *name, const char *solver, int64_t n, const int64_t *h_colind,
               const int64_t *h_row, int64_t m, const int64_t *a_colind, const int64_t *a_row,
               const cffi_dict *opts, cffi_function **out);
/* Load and register CasADi's conic plugin `name` (libcasadi_conic_<name>.so) from the directory
 * `dir`, searched before CasADi's own paths for this one load (GlobalOptions::casadipath is
 * restored after it). The caller checks which files were mapped: CasADi falls back to its other
 * search paths when the file is not in `dir`, and a plugin registered already is not reloaded. */
int cffi_load_conic_plugin(const char *name, const char *dir);
/* Load the shared library at `path` (a BLAS/LAPACK with the soname libcasadi-tp-openblas.so.0)
 * and keep it loaded, then load CasADi's IPOPT plugin: its MUMPS and IPOPT bind to that
 * library, glibc matching the soname already loaded. The caller checks which files were
 * mapped. */
int cffi_load_blas(const char *path);
/* The build string of the loaded libcasadi-tp-openblas.so.0 (openblas_get_config) and its
 * thread count, or an error when none is loaded yet (CasADi loads it with the IPOPT plugin). */
int cffi_blas_config(char **out);
/* Statistics of the last evaluation (e.g. an NLP solve), as a JSON object. */
int cffi_function_stats_json(const cffi_function *f, char **out);
int cffi_function_repr(const cffi_function *f, char **out);

#ifdef __cplusplus
}
#endif

#endif /* CASADI_FFI_H */
