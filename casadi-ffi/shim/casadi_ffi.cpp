// casadi_ffi.cpp: implementation of casadi_ffi.h over CasADi's C++ API.
//
// Every extern "C" entry point runs its body inside guard(), which catches std::exception and
// anything else, stores the message in a thread-local string and returns CFFI_ERR. Handles are
// heap-allocated C++ objects behind opaque struct pointers.
#include "casadi_ffi.h"

#include <casadi/casadi.hpp>
#include <casadi/config.h>

#include <dlfcn.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <sstream>
#include <string>
#include <vector>

using casadi::Dict;
using casadi::DM;
using casadi::Function;
using casadi::GenericType;
using casadi::MX;
using casadi::Slice;
using casadi::Sparsity;
using casadi::SX;

struct cffi_sx {
  SX v;
};
struct cffi_mx {
  MX v;
};
struct cffi_function {
  Function v;
};
struct cffi_dict {
  Dict v;
};

namespace {

thread_local std::string last_error;

// CasADi's symbolic core is not safe for concurrent use: building SX Functions or Jacobians in
// two threads at once crashed in SXFunction::ad_forward (shared expression nodes carry mutable
// scratch fields). Every entry point therefore holds this process-wide lock; handles are
// additionally !Send on the Rust side.
std::recursive_mutex &casadi_lock() {
  static std::recursive_mutex m;
  return m;
}

template <class F>
int guard(F &&body) {
  std::lock_guard<std::recursive_mutex> lock(casadi_lock());
  try {
    body();
    return CFFI_OK;
  } catch (const std::exception &e) {
    last_error = e.what();
  } catch (...) {
    last_error = "unknown C++ exception inside CasADi";
  }
  return CFFI_ERR;
}

char *dup_string(const std::string &s) {
  char *out = static_cast<char *>(std::malloc(s.size() + 1));
  if (out == nullptr) throw std::bad_alloc();
  std::memcpy(out, s.c_str(), s.size() + 1);
  return out;
}

void require(bool ok, const char *what) {
  if (!ok) throw std::invalid_argument(what);
}

// Handle type <-> matrix type.
template <class M> struct Handle;
template <> struct Handle<SX> { using type = cffi_sx; };
template <> struct Handle<MX> { using type = cffi_mx; };

template <class M> typename Handle<M>::type *wrap(M m) {
  return new typename Handle<M>::type{std::move(m)};
}

template <class M, class H> std::vector<M> unwrap_all(const H *const *xs, size_t n) {
  std::vector<M> out;
  out.reserve(n);
  for (size_t i = 0; i < n; ++i) {
    require(xs[i] != nullptr, "null expression handle");
    out.push_back(xs[i]->v);
  }
  return out;
}

template <class M> M unary(int op, const M &a) {
  switch (op) {
    case CFFI_NEG: return -a;
    case CFFI_EXP: return exp(a);
    case CFFI_LOG: return log(a);
    case CFFI_SQRT: return sqrt(a);
    case CFFI_SIN: return sin(a);
    case CFFI_COS: return cos(a);
    case CFFI_TAN: return tan(a);
    case CFFI_TANH: return tanh(a);
    case CFFI_ABS: return fabs(a);
    case CFFI_SIGN: return sign(a);
    case CFFI_TRANSPOSE: return a.T();
    case CFFI_SUM: return sum1(sum2(a));
    case CFFI_SQ: return sq(a);
    case CFFI_FLOOR: return floor(a);
    case CFFI_ERF: return erf(a);
    case CFFI_NOT: return !a;
    case CFFI_NORM2: return norm_fro(a);
    default: throw std::invalid_argument("unknown unary operation code " + std::to_string(op));
  }
}

template <class M> M binary(int op, const M &a, const M &b) {
  switch (op) {
    case CFFI_ADD: return a + b;
    case CFFI_SUB: return a - b;
    case CFFI_MUL: return a * b;
    case CFFI_DIV: return a / b;
    case CFFI_POW: return pow(a, b);
    case CFFI_MTIMES: return mtimes(a, b);
    case CFFI_FMIN: return fmin(a, b);
    case CFFI_FMAX: return fmax(a, b);
    case CFFI_LT: return a < b;
    case CFFI_LE: return a <= b;
    case CFFI_GT: return a > b;
    case CFFI_GE: return a >= b;
    case CFFI_EQ: return a == b;
    case CFFI_NE: return a != b;
    case CFFI_ATAN2: return atan2(a, b);
    case CFFI_DOT: return dot(a, b);
    case CFFI_AND: return a && b;
    case CFFI_OR: return a || b;
    default: throw std::invalid_argument("unknown binary operation code " + std::to_string(op));
  }
}

void write_sparsity(const Sparsity &sp, int64_t *colind, int64_t *row) {
  if (colind != nullptr) {
    const casadi_int *c = sp.colind();
    for (casadi_int i = 0; i <= sp.size2(); ++i) colind[i] = static_cast<int64_t>(c[i]);
  }
  if (row != nullptr) {
    const casadi_int *r = sp.row();
    for (casadi_int i = 0; i < sp.nnz(); ++i) row[i] = static_cast<int64_t>(r[i]);
  }
}

void json_string(std::ostringstream &os, const std::string &s) {
  os << '"';
  for (unsigned char c : s) {
    switch (c) {
      case '"': os << "\\\""; break;
      case '\\': os << "\\\\"; break;
      case '\n': os << "\\n"; break;
      case '\t': os << "\\t"; break;
      case '\r': os << "\\r"; break;
      default:
        if (c < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", c);
          os << buf;
        } else {
          os << c;
        }
    }
  }
  os << '"';
}

void json_double(std::ostringstream &os, double x) {
  if (std::isfinite(x)) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.17g", x);
    os << buf;
  } else {
    os << "null";  // JSON has no NaN/Inf
  }
}

void json_value(std::ostringstream &os, const GenericType &g);

void json_dict(std::ostringstream &os, const Dict &d) {
  os << '{';
  bool first = true;
  for (const auto &kv : d) {
    if (!first) os << ',';
    first = false;
    json_string(os, kv.first);
    os << ':';
    json_value(os, kv.second);
  }
  os << '}';
}

void json_value(std::ostringstream &os, const GenericType &g) {
  if (g.is_bool()) {
    os << (g.as_bool() ? "true" : "false");
  } else if (g.is_int()) {
    os << g.as_int();
  } else if (g.is_double()) {
    json_double(os, g.as_double());
  } else if (g.is_string()) {
    json_string(os, g.as_string());
  } else if (g.is_dict()) {
    json_dict(os, g.as_dict());
  } else if (g.is_bool_vector()) {
    const auto &v = g.as_bool_vector();
    os << '[';
    for (size_t i = 0; i < v.size(); ++i) os << (i ? "," : "") << (v[i] ? "true" : "false");
    os << ']';
  } else if (g.is_int_vector()) {
    const auto &v = g.as_int_vector();
    os << '[';
    for (size_t i = 0; i < v.size(); ++i) os << (i ? "," : "") << v[i];
    os << ']';
  } else if (g.is_double_vector()) {
    const auto &v = g.as_double_vector();
    os << '[';
    for (size_t i = 0; i < v.size(); ++i) {
      if (i) os << ',';
      json_double(os, v[i]);
    }
    os << ']';
  } else if (g.is_string_vector()) {
    const auto &v = g.as_string_vector();
    os << '[';
    for (size_t i = 0; i < v.size(); ++i) {
      if (i) os << ',';
      json_string(os, v[i]);
    }
    os << ']';
  } else {
    std::ostringstream s;
    s << g;
    json_string(os, s.str());
  }
}

// ---- generic implementations shared by SX and MX ----

template <class M> void do_sym(const char *name, int64_t rows, int64_t cols, M *out) {
  require(name != nullptr, "null name");
  require(rows >= 0 && cols >= 0, "negative dimension");
  *out = M::sym(name, static_cast<casadi_int>(rows), static_cast<casadi_int>(cols));
}

template <class M> M from_dense(const double *data, int64_t rows, int64_t cols) {
  require(rows >= 0 && cols >= 0, "negative dimension");
  std::vector<double> v(data, data + rows * cols);
  return M(DM(Sparsity::dense(static_cast<casadi_int>(rows), static_cast<casadi_int>(cols)), v));
}

template <class M> M from_dense_sparse(const double *data, int64_t rows, int64_t cols) {
  require(rows >= 0 && cols >= 0, "negative dimension");
  std::vector<double> v(data, data + rows * cols);
  DM d(Sparsity::dense(static_cast<casadi_int>(rows), static_cast<casadi_int>(cols)), v);
  return M(sparsify(d));
}

template <class M> M block(const M &a, int64_t r0, int64_t r1, int64_t c0, int64_t c1) {
  require(0 <= r0 && r0 <= r1 && r1 <= a.size1(), "row range out of bounds");
  require(0 <= c0 && c0 <= c1 && c1 <= a.size2(), "column range out of bounds");
  return a(Slice(static_cast<casadi_int>(r0), static_cast<casadi_int>(r1)),
           Slice(static_cast<casadi_int>(c0), static_cast<casadi_int>(c1)));
}

template <class M> M nz(const M &a, const int64_t *idx, size_t n) {
  std::vector<casadi_int> k(idx, idx + n);
  for (auto i : k) require(0 <= i && i < a.nnz(), "nonzero index out of bounds");
  M m;
  a.get_nz(m, false, casadi::IM(k));
  return m;
}

template <class M> void eval_constant(const M &a, double *out) {
  Function f("cffi_const", std::vector<M>{}, std::vector<M>{densify(a)});
  std::vector<DM> res = f(std::vector<DM>{});
  const std::vector<double> &nzv = res.at(0).nonzeros();
  std::copy(nzv.begin(), nzv.end(), out);
}

template <class M>
Function make_function(const char *name, const M *const *in, const char *const *in_names,
                       size_t n_in, const M *const *outs, const char *const *out_names,
                       size_t n_out, const cffi_dict *opts) {
  require(name != nullptr, "null function name");
  std::vector<M> vin, vout;
  std::vector<std::string> nin, nout;
  for (size_t i = 0; i < n_in; ++i) {
    require(in[i] != nullptr, "null input expression");
    vin.push_back(*in[i]);
    nin.push_back(in_names ? in_names[i] : "i" + std::to_string(i));
  }
  for (size_t i = 0; i < n_out; ++i) {
    require(outs[i] != nullptr, "null output expression");
    vout.push_back(*outs[i]);
    nout.push_back(out_names ? out_names[i] : "o" + std::to_string(i));
  }
  return Function(name, vin, vout, nin, nout, opts ? opts->v : Dict());
}

template <class M, class H>
void call(const cffi_function *f, const H *const *args, size_t n_args, H **outs, size_t n_outs) {
  require(f != nullptr, "null function handle");
  std::vector<M> a = unwrap_all<M>(args, n_args);
  std::vector<M> r = f->v(a);
  require(r.size() == n_outs, "wrong number of output slots for this function");
  for (size_t i = 0; i < n_outs; ++i) outs[i] = wrap<M>(r[i]);
}

template <class M>
Function nlpsol(const char *name, const char *solver, const M *x, const M *f, const M *g,
                const M *p, const cffi_dict *opts) {
  require(name != nullptr && solver != nullptr, "null name");
  require(x != nullptr && f != nullptr, "nlpsol needs x and f");
  std::map<std::string, M> nlp;
  nlp["x"] = *x;
  nlp["f"] = *f;
  if (g != nullptr) nlp["g"] = *g;
  if (p != nullptr) nlp["p"] = *p;
  return casadi::nlpsol(name, solver, nlp, opts ? opts->v : Dict());
}

template <class M>
Function qpsol(const char *name, const char *solver, const M *x, const M *f, const M *g,
               const M *p, const cffi_dict *opts) {
  require(name != nullptr && solver != nullptr, "null name");
  require(x != nullptr && f != nullptr, "qpsol needs x and f");
  std::map<std::string, M> qp;
  qp["x"] = *x;
  qp["f"] = *f;
  if (g != nullptr) qp["g"] = *g;
  if (p != nullptr) qp["p"] = *p;
  return casadi::qpsol(name, solver, qp, opts ? opts->v : Dict());
}

}  // namespace

extern "C" {

const char *cffi_last_error(void) { return last_error.c_str(); }

void cffi_string_free(char *s) { std::free(s); }

const char *cffi_casadi_version(void) { return CASADI_VERSION_STRING; }
const char *cffi_casadi_runtime_version(void) { return casadi::CasadiMeta::version(); }

cffi_dict *cffi_dict_new(void) {
  std::lock_guard<std::recursive_mutex> lock(casadi_lock());
  try {
    return new cffi_dict{};
  } catch (...) {
    return nullptr;
  }
}
void cffi_dict_free(cffi_dict *d) {
  std::lock_guard<std::recursive_mutex> lock(casadi_lock());
  delete d;
}
int cffi_dict_set_bool(cffi_dict *d, const char *key, int value) {
  return guard([&] { d->v[key] = static_cast<bool>(value); });
}
int cffi_dict_set_int(cffi_dict *d, const char *key, int64_t value) {
  return guard([&] { d->v[key] = static_cast<casadi_int>(value); });
}
int cffi_dict_set_double(cffi_dict *d, const char *key, double value) {
  return guard([&] { d->v[key] = value; });
}
int cffi_dict_set_string(cffi_dict *d, const char *key, const char *value) {
  return guard([&] { d->v[key] = std::string(value); });
}
int cffi_dict_set_dict(cffi_dict *d, const char *key, const cffi_dict *value) {
  return guard([&] { d->v[key] = value->v; });
}
int cffi_dict_set_double_vector(cffi_dict *d, const char *key, const double *values, size_t n) {
  return guard([&] { d->v[key] = std::vector<double>(values, values + n); });
}
int cffi_dict_set_int_vector(cffi_dict *d, const char *key, const int64_t *values, size_t n) {
  return guard([&] {
    std::vector<casadi_int> v(n);
    for (size_t i = 0; i < n; ++i) v[i] = static_cast<casadi_int>(values[i]);
    d->v[key] = v;
  });
}
int cffi_dict_set_bool_vector(cffi_dict *d, const char *key, const int *values, size_t n) {
  return guard([&] {
    std::vector<bool> v(n);
    for (size_t i = 0; i < n; ++i) v[i] = values[i] != 0;
    d->v[key] = v;
  });
}
int cffi_dict_set_string_vector(cffi_dict *d, const char *key, const char *const *values,
                                size_t n) {
  return guard([&] { d->v[key] = std::vector<std::string>(values, values + n); });
}

#define CFFI_DEFINE_EXPR(T, P, M)                                                                 \
  int P##_sym(const char *name, int64_t rows, int64_t cols, T **out) {                            \
    return guard([&] {                                                                            \
      M m;                                                                                        \
      do_sym<M>(name, rows, cols, &m);                                                            \
      *out = wrap<M>(m);                                                                          \
    });                                                                                           \
  }                                                                                               \
  int P##_from_dense(const double *data, int64_t rows, int64_t cols, T **out) {                   \
    return guard([&] { *out = wrap<M>(from_dense<M>(data, rows, cols)); });                       \
  }                                                                                                \
  int P##_from_dense_sparse(const double *data, int64_t rows, int64_t cols, T **out) {            \
    return guard([&] { *out = wrap<M>(from_dense_sparse<M>(data, rows, cols)); });                \
  }                                                                                               \
  int P##_zeros(int64_t rows, int64_t cols, T **out) {                                            \
    return guard([&] {                                                                            \
      require(rows >= 0 && cols >= 0, "negative dimension");                                      \
      *out = wrap<M>(M::zeros(static_cast<casadi_int>(rows), static_cast<casadi_int>(cols)));                                                       \
    });                                                                                           \
  }                                                                                               \
  int P##_clone(const T *a, T **out) { return guard([&] { *out = wrap<M>(a->v); }); }             \
  void P##_free(T *a) {                                                                           \
    std::lock_guard<std::recursive_mutex> lock(casadi_lock());                                    \
    delete a;                                                                                     \
  }                                                                                               \
  int P##_size(const T *a, int64_t *rows, int64_t *cols, int64_t *nnz) {                          \
    return guard([&] {                                                                            \
      *rows = a->v.size1();                                                                       \
      *cols = a->v.size2();                                                                       \
      *nnz = a->v.nnz();                                                                          \
    });                                                                                           \
  }                                                                                               \
  int P##_sparsity(const T *a, int64_t *colind, int64_t *row) {                                   \
    return guard([&] { write_sparsity(a->v.sparsity(), colind, row); });                          \
  }                                                                                               \
  int P##_unary(int op, const T *a, T **out) {                                                    \
    return guard([&] { *out = wrap<M>(unary<M>(op, a->v)); });                                    \
  }                                                                                               \
  int P##_binary(int op, const T *a, const T *b, T **out) {                                       \
    return guard([&] { *out = wrap<M>(binary<M>(op, a->v, b->v)); });                             \
  }                                                                                               \
  int P##_if_else(const T *cond, const T *if_true, const T *if_false, T **out) {                  \
    return guard([&] { *out = wrap<M>(if_else(cond->v, if_true->v, if_false->v)); });     \
  }                                                                                               \
  int P##_vertcat(const T *const *parts, size_t n, T **out) {                                     \
    return guard([&] { *out = wrap<M>(M::vertcat(unwrap_all<M>(parts, n))); });                  \
  }                                                                                               \
  int P##_horzcat(const T *const *parts, size_t n, T **out) {                                     \
    return guard([&] { *out = wrap<M>(M::horzcat(unwrap_all<M>(parts, n))); });                  \
  }                                                                                               \
  int P##_block(const T *a, int64_t r0, int64_t r1, int64_t c0, int64_t c1, T **out) {            \
    return guard([&] { *out = wrap<M>(block<M>(a->v, r0, r1, c0, c1)); });                        \
  }                                                                                               \
  int P##_nz(const T *a, const int64_t *idx, size_t n, T **out) {                                 \
    return guard([&] { *out = wrap<M>(nz<M>(a->v, idx, n)); });                                   \
  }                                                                                               \
  int P##_reshape(const T *a, int64_t rows, int64_t cols, T **out) {                              \
    return guard([&] { *out = wrap<M>(reshape(a->v, static_cast<casadi_int>(rows), static_cast<casadi_int>(cols))); });                     \
  }                                                                                               \
  int P##_jacobian(const T *f, const T *x, T **out) {                                             \
    return guard([&] { *out = wrap<M>(jacobian(f->v, x->v)); });                          \
  }                                                                                               \
  int P##_gradient(const T *f, const T *x, T **out) {                                             \
    return guard([&] { *out = wrap<M>(gradient(f->v, x->v)); });                          \
  }                                                                                               \
  int P##_hessian(const T *f, const T *x, T **out) {                                              \
    return guard([&] { *out = wrap<M>(hessian(f->v, x->v)); });                           \
  }                                                                                               \
  int P##_substitute(const T *ex, const T *v, const T *vdef, T **out) {                           \
    return guard([&] { *out = wrap<M>(substitute(ex->v, v->v, vdef->v)); });              \
  }                                                                                               \
  int P##_is_symbolic(const T *a, int *out) {                                                     \
    return guard([&] { *out = a->v.is_valid_input() ? 1 : 0; });                                  \
  }                                                                                               \
  int P##_depends_on(const T *f, const T *x, int *out) {                                          \
    return guard([&] { *out = depends_on(f->v, x->v) ? 1 : 0; });                         \
  }                                                                                               \
  int P##_eval_constant(const T *a, double *dense_out) {                                          \
    return guard([&] { eval_constant<M>(a->v, dense_out); });                                     \
  }                                                                                               \
  int P##_repr(const T *a, char **out) {                                                          \
    return guard([&] {                                                                            \
      std::ostringstream os;                                                                      \
      os << a->v;                                                                                 \
      *out = dup_string(os.str());                                                                \
    });                                                                                           \
  }                                                                                               \
  int P##_function(const char *name, const T *const *inputs, const char *const *input_names,      \
                   size_t n_in, const T *const *outputs, const char *const *output_names,         \
                   size_t n_out, const cffi_dict *opts, cffi_function **out) {                    \
    return guard([&] {                                                                            \
      std::vector<const M *> in(n_in), outv(n_out);                                               \
      for (size_t i = 0; i < n_in; ++i) in[i] = inputs[i] ? &inputs[i]->v : nullptr;              \
      for (size_t i = 0; i < n_out; ++i) outv[i] = outputs[i] ? &outputs[i]->v : nullptr;         \
      *out = new cffi_function{make_function<M>(name, in.data(), input_names, n_in, outv.data(),   \
                                                output_names, n_out, opts)};                      \
    });                                                                                           \
  }                                                                                               \
  int P##_call(const cffi_function *f, const T *const *args, size_t n_args, T **outs,             \
               size_t n_outs) {                                                                   \
    return guard([&] { call<M, T>(f, args, n_args, outs, n_outs); });                             \
  }                                                                                               \
  int P##_nlpsol(const char *name, const char *solver, const T *x, const T *f, const T *g,        \
                 const T *p, const cffi_dict *opts, cffi_function **out) {                        \
    return guard([&] {                                                                            \
      *out = new cffi_function{nlpsol<M>(name, solver, x ? &x->v : nullptr, f ? &f->v : nullptr,  \
                                         g ? &g->v : nullptr, p ? &p->v : nullptr, opts)};        \
    });                                                                                           \
  }                                                                                               \
  int P##_qpsol(const char *name, const char *solver, const T *x, const T *f, const T *g,         \
                const T *p, const cffi_dict *opts, cffi_function **out) {                         \
    return guard([&] {                                                                            \
      *out = new cffi_function{qpsol<M>(name, solver, x ? &x->v : nullptr, f ? &f->v : nullptr,   \
                                        g ? &g->v : nullptr, p ? &p->v : nullptr, opts)};         \
    });                                                                                           \
  }

CFFI_DEFINE_EXPR(cffi_sx, cffi_sx, SX)
CFFI_DEFINE_EXPR(cffi_mx, cffi_mx, MX)

int cffi_sx_integrator(const char *name, const char *plugin, const cffi_sx *x, const cffi_sx *p,
                       const cffi_sx *ode, double t0, const double *tout, size_t n_tout,
                       const cffi_dict *opts, cffi_function **out) {
  return guard([&] {
    require(name != nullptr && plugin != nullptr, "null name");
    require(x != nullptr && p != nullptr && ode != nullptr, "integrator needs x, p and ode");
    require(tout != nullptr && n_tout > 0, "integrator needs output times");
    casadi::SXDict dae{{"x", x->v}, {"p", p->v}, {"ode", ode->v}};
    std::vector<double> grid(tout, tout + n_tout);
    *out = new cffi_function{casadi::integrator(name, plugin, dae, t0, grid, opts ? opts->v : Dict())};
  });
}

void cffi_function_free(cffi_function *f) {
  std::lock_guard<std::recursive_mutex> lock(casadi_lock());
  delete f;
}
int cffi_function_clone(const cffi_function *f, cffi_function **out) {
  return guard([&] { *out = new cffi_function{f->v}; });
}
int cffi_function_n_in(const cffi_function *f, int64_t *out) {
  return guard([&] { *out = f->v.n_in(); });
}
int cffi_function_n_out(const cffi_function *f, int64_t *out) {
  return guard([&] { *out = f->v.n_out(); });
}
int cffi_function_name(const cffi_function *f, char **out) {
  return guard([&] { *out = dup_string(f->v.name()); });
}
int cffi_function_name_in(const cffi_function *f, int64_t i, char **out) {
  return guard([&] { *out = dup_string(f->v.name_in(i)); });
}
int cffi_function_name_out(const cffi_function *f, int64_t i, char **out) {
  return guard([&] { *out = dup_string(f->v.name_out(i)); });
}
int cffi_function_size_in(const cffi_function *f, int64_t i, int64_t *rows, int64_t *cols,
                          int64_t *nnz) {
  return guard([&] {
    require(0 <= i && i < f->v.n_in(), "input index out of range");
    const Sparsity &sp = f->v.sparsity_in(i);
    *rows = sp.size1();
    *cols = sp.size2();
    *nnz = sp.nnz();
  });
}
int cffi_function_size_out(const cffi_function *f, int64_t i, int64_t *rows, int64_t *cols,
                           int64_t *nnz) {
  return guard([&] {
    require(0 <= i && i < f->v.n_out(), "output index out of range");
    const Sparsity &sp = f->v.sparsity_out(i);
    *rows = sp.size1();
    *cols = sp.size2();
    *nnz = sp.nnz();
  });
}
int cffi_function_sparsity_in(const cffi_function *f, int64_t i, int64_t *colind, int64_t *row) {
  return guard([&] {
    require(0 <= i && i < f->v.n_in(), "input index out of range");
    write_sparsity(f->v.sparsity_in(i), colind, row);
  });
}
int cffi_function_sparsity_out(const cffi_function *f, int64_t i, int64_t *colind,
                               int64_t *row) {
  return guard([&] {
    require(0 <= i && i < f->v.n_out(), "output index out of range");
    write_sparsity(f->v.sparsity_out(i), colind, row);
  });
}
int cffi_function_eval(const cffi_function *f, const double *const *args, size_t n_args,
                       double *const *res, size_t n_res) {
  return guard([&] {
    require(static_cast<casadi_int>(n_args) == f->v.n_in(), "wrong number of arguments");
    require(static_cast<casadi_int>(n_res) == f->v.n_out(), "wrong number of results");
    std::vector<const double *> a(args, args + n_args);
    std::vector<double *> r(res, res + n_res);
    f->v(a, r);
  });
}
int cffi_function_jacobian(const cffi_function *f, cffi_function **out) {
  return guard([&] { *out = new cffi_function{f->v.jacobian()}; });
}
int cffi_function_expand(const cffi_function *f, cffi_function **out) {
  return guard([&] { *out = new cffi_function{f->v.expand()}; });
}
int cffi_function_map(const cffi_function *f, int64_t n, const char *parallelization,
                      cffi_function **out) {
  return guard([&] {
    require(n >= 1, "map needs n >= 1");
    *out = new cffi_function{f->v.map(static_cast<casadi_int>(n), parallelization ? parallelization : "serial")};
  });
}
int cffi_function_save(const cffi_function *f, const char *path) {
  return guard([&] { f->v.save(path); });
}
int cffi_function_load(const char *path, cffi_function **out) {
  return guard([&] { *out = new cffi_function{Function::load(path)}; });
}
int cffi_nlpsol_codegen(const cffi_function *solver, const char *name, char **out) {
  return guard([&] {
    require(solver != nullptr && name != nullptr, "null argument");
    // What Function::generate_dependencies writes (the oracle "nlp" and its derivative
    // functions nlp_f, nlp_grad_f, nlp_jac_g, nlp_hess_l, ...), as a string instead of a file
    // in the working directory.
    casadi::CodeGenerator gen(name);
    gen.add(solver->v.oracle());
    for (const std::string &fname : solver->v.get_function()) gen.add(solver->v.get_function(fname));
    *out = dup_string(gen.dump());
  });
}
int cffi_function_codegen(const cffi_function *const *fs, size_t n, const char *name, char **out) {
  return guard([&] {
    require(name != nullptr && (fs != nullptr || n == 0), "null argument");
    casadi::CodeGenerator gen(name);
    for (size_t i = 0; i < n; ++i) {
      require(fs[i] != nullptr, "null function");
      gen.add(fs[i]->v);
    }
    *out = dup_string(gen.dump());
  });
}
int cffi_external(const char *name, const char *library, cffi_function **out) {
  return guard([&] {
    require(name != nullptr && library != nullptr, "null argument");
    *out = new cffi_function{casadi::external(name, std::string(library))};
  });
}
int cffi_nlpsol_library(const char *name, const char *solver, const char *library,
                        const cffi_dict *opts, cffi_function **out) {
  return guard([&] {
    require(name != nullptr && solver != nullptr && library != nullptr, "null argument");
    *out = new cffi_function{
        casadi::nlpsol(name, solver, std::string(library), opts ? opts->v : Dict())};
  });
}
int cffi_conic(const char *name, const char *solver, int64_t n, const int64_t *h_colind,
               const int64_t *h_row, int64_t m, const int64_t *a_colind, const int64_t *a_row,
               const cffi_dict *opts, cffi_function **out) {
  return guard([&] {
    require(name != nullptr && solver != nullptr, "null name");
    require(n >= 0 && m >= 0 && h_colind != nullptr && a_colind != nullptr, "bad QP sizes");
    auto ccs = [](int64_t rows, int64_t cols, const int64_t *colind, const int64_t *row) {
      std::vector<casadi_int> ci(colind, colind + cols + 1);
      std::vector<casadi_int> r(row, row + ci.back());
      return Sparsity(static_cast<casadi_int>(rows), static_cast<casadi_int>(cols), ci, r);
    };
    std::map<std::string, Sparsity> st;
    st["h"] = ccs(n, n, h_colind, h_row);
    st["a"] = ccs(m, n, a_colind, a_row);
    *out = new cffi_function{casadi::conic(name, solver, st, opts ? opts->v : Dict())};
  });
}
int cffi_load_conic_plugin(const char *name, const char *dir) {
  return guard([&] {
    require(name != nullptr && dir != nullptr, "null plugin name or directory");
    const std::string previous = casadi::GlobalOptions::getCasadiPath();
    casadi::GlobalOptions::setCasadiPath(dir);
    try {
      casadi::load_conic(name);
    } catch (...) {
      casadi::GlobalOptions::setCasadiPath(previous);
      throw;
    }
    casadi::GlobalOptions::setCasadiPath(previous);
  });
}
int cffi_load_blas(const char *path) {
  return guard([&] {
    require(path != nullptr, "null library path");
    // Never closed: the process's BLAS from now on. Its thread count comes from the
    // environment (OPENBLAS_NUM_THREADS / OMP_NUM_THREADS), as the wheel's does.
    void *h = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (h == nullptr) {
      const char *e = dlerror();
      throw std::runtime_error(std::string("cannot load ") + path + ": " + (e ? e : "?"));
    }
    casadi::load_nlpsol("ipopt");
  });
}
int cffi_blas_config(char **out) {
  return guard([&] {
    void *h = dlopen("libcasadi-tp-openblas.so.0", RTLD_NOW | RTLD_NOLOAD);
    require(h != nullptr, "no libcasadi-tp-openblas.so.0 is loaded");
    auto config = reinterpret_cast<const char *(*)()>(dlsym(h, "openblas_get_config"));
    auto threads = reinterpret_cast<int (*)()>(dlsym(h, "openblas_get_num_threads"));
    std::string text;
    if (config != nullptr) {
      text = config();
      if (threads != nullptr) {
        const int n = threads();
        text += " (" + std::to_string(n) + (n == 1 ? " thread)" : " threads)");
      }
    }
    dlclose(h);  // NOLOAD took a reference of its own; the library stays loaded
    require(config != nullptr, "the loaded BLAS has no openblas_get_config");
    *out = dup_string(text);
  });
}
int cffi_function_stats_json(const cffi_function *f, char **out) {
  return guard([&] {
    std::ostringstream os;
    json_dict(os, f->v.stats());
    *out = dup_string(os.str());
  });
}
int cffi_function_repr(const cffi_function *f, char **out) {
  return guard([&] {
    std::ostringstream os;
    os << f->v;
    *out = dup_string(os.str());
  });
}

}  // extern "C"
