//! Symbolic matrices: [`Sx`] (scalar expression graphs, fast to evaluate and differentiate) and
//! [`Mx`] (matrix expression graphs that can call [`Function`]s, cheap to build for large
//! structured problems). Both implement [`Expr`]; arithmetic operators are elementwise, matrix
//! products use [`Expr::mtimes`].
//!
//! The operators (`+ - * /`, unary `-`) cannot return `Result`: they panic with CasADi's message
//! if the shapes are incompatible (a programming error). Every such operation has a checked
//! counterpart ([`Expr::try_binary`]) that returns the error instead.
use std::ffi::{CStr, CString};
use std::marker::PhantomData;
use std::ptr::NonNull;

use crate::error::{check, invalid, Error, Result};
use crate::function::Function;
use crate::sparsity::Sparsity;
use crate::sys;

/// Elementwise unary operations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unary {
    Neg,
    Exp,
    Log,
    Sqrt,
    Sin,
    Cos,
    Tan,
    Tanh,
    Abs,
    Sign,
    Sq,
    Floor,
    Erf,
    Not,
}

/// Elementwise (or matrix, for `Mtimes`/`Dot`) binary operations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Binary {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
    Mtimes,
    Fmin,
    Fmax,
    Lt,
    Le,
    Gt,
    Ge,
    Eq,
    Ne,
    Atan2,
    Dot,
    And,
    Or,
}

impl Unary {
    fn code(self) -> i32 {
        (match self {
            Unary::Neg => sys::CFFI_NEG,
            Unary::Exp => sys::CFFI_EXP,
            Unary::Log => sys::CFFI_LOG,
            Unary::Sqrt => sys::CFFI_SQRT,
            Unary::Sin => sys::CFFI_SIN,
            Unary::Cos => sys::CFFI_COS,
            Unary::Tan => sys::CFFI_TAN,
            Unary::Tanh => sys::CFFI_TANH,
            Unary::Abs => sys::CFFI_ABS,
            Unary::Sign => sys::CFFI_SIGN,
            Unary::Sq => sys::CFFI_SQ,
            Unary::Floor => sys::CFFI_FLOOR,
            Unary::Erf => sys::CFFI_ERF,
            Unary::Not => sys::CFFI_NOT,
        }) as i32
    }
}

impl Binary {
    fn code(self) -> i32 {
        (match self {
            Binary::Add => sys::CFFI_ADD,
            Binary::Sub => sys::CFFI_SUB,
            Binary::Mul => sys::CFFI_MUL,
            Binary::Div => sys::CFFI_DIV,
            Binary::Pow => sys::CFFI_POW,
            Binary::Mtimes => sys::CFFI_MTIMES,
            Binary::Fmin => sys::CFFI_FMIN,
            Binary::Fmax => sys::CFFI_FMAX,
            Binary::Lt => sys::CFFI_LT,
            Binary::Le => sys::CFFI_LE,
            Binary::Gt => sys::CFFI_GT,
            Binary::Ge => sys::CFFI_GE,
            Binary::Eq => sys::CFFI_EQ,
            Binary::Ne => sys::CFFI_NE,
            Binary::Atan2 => sys::CFFI_ATAN2,
            Binary::Dot => sys::CFFI_DOT,
            Binary::And => sys::CFFI_AND,
            Binary::Or => sys::CFFI_OR,
        }) as i32
    }
}

pub(crate) mod sealed {
    /// Raw-handle plumbing shared by [`super::Sx`] and [`super::Mx`]; not part of the public API.
    pub trait Raw {
        type Handle;
        fn handle(&self) -> *const Self::Handle;
        /// # Safety
        /// `p` must be a valid handle freshly returned by the shim (ownership is taken).
        unsafe fn from_handle(p: *mut Self::Handle) -> Self;
        /// # Safety
        /// All pointers must be valid for the shim's function of the same name.
        #[allow(clippy::too_many_arguments)]
        unsafe fn ffi_function(
            name: *const std::os::raw::c_char,
            inputs: *const *const Self::Handle,
            input_names: *const *const std::os::raw::c_char,
            n_in: usize,
            outputs: *const *const Self::Handle,
            output_names: *const *const std::os::raw::c_char,
            n_out: usize,
            opts: *const crate::sys::cffi_dict,
            out: *mut *mut crate::sys::cffi_function,
        ) -> i32;
        /// # Safety
        /// All pointers must be valid for the shim's function of the same name.
        unsafe fn ffi_call(
            f: *const crate::sys::cffi_function,
            args: *const *const Self::Handle,
            n_args: usize,
            outs: *mut *mut Self::Handle,
            n_outs: usize,
        ) -> i32;
        /// # Safety
        /// All pointers must be valid for the shim's function of the same name.
        #[allow(clippy::too_many_arguments)]
        unsafe fn ffi_nlpsol(
            name: *const std::os::raw::c_char,
            solver: *const std::os::raw::c_char,
            x: *const Self::Handle,
            f: *const Self::Handle,
            g: *const Self::Handle,
            p: *const Self::Handle,
            opts: *const crate::sys::cffi_dict,
            out: *mut *mut crate::sys::cffi_function,
        ) -> i32;
        /// # Safety
        /// All pointers must be valid for the shim's function of the same name.
        #[allow(clippy::too_many_arguments)]
        unsafe fn ffi_qpsol(
            name: *const std::os::raw::c_char,
            solver: *const std::os::raw::c_char,
            x: *const Self::Handle,
            f: *const Self::Handle,
            g: *const Self::Handle,
            p: *const Self::Handle,
            opts: *const crate::sys::cffi_dict,
            out: *mut *mut crate::sys::cffi_function,
        ) -> i32;
    }
}

pub(crate) fn cstring(s: &str) -> Result<CString> {
    CString::new(s).map_err(|_| Error::Invalid(format!("string contains a NUL byte: {s:?}")))
}

/// Operations common to [`Sx`] and [`Mx`]. Shapes are (rows, cols); vectors are columns.
pub trait Expr:
    sealed::Raw
    + Clone
    + std::fmt::Debug
    + std::fmt::Display
    + Sized
    + std::ops::Add<Self, Output = Self>
    + std::ops::Sub<Self, Output = Self>
    + std::ops::Mul<Self, Output = Self>
    + std::ops::Div<Self, Output = Self>
    + std::ops::Add<f64, Output = Self>
    + std::ops::Sub<f64, Output = Self>
    + std::ops::Mul<f64, Output = Self>
    + std::ops::Div<f64, Output = Self>
{
    /// "SX" or "MX".
    const KIND: &'static str;

    /// A purely symbolic `rows x cols` matrix named `name`.
    fn sym(name: &str, rows: usize, cols: usize) -> Result<Self>;
    /// A constant from dense column-major data.
    fn from_dense(rows: usize, cols: usize, data: &[f64]) -> Result<Self>;
    /// A constant from dense column-major data with its exact zeros made structural (a sparse
    /// matrix: products and derivatives skip them).
    fn from_dense_sparse(rows: usize, cols: usize, data: &[f64]) -> Result<Self>;
    /// A `rows x cols` matrix of structural zeros.
    fn zeros(rows: usize, cols: usize) -> Result<Self>;
    /// (rows, cols, structural nonzeros).
    fn dims(&self) -> (usize, usize, usize);
    /// Elementwise unary operation.
    fn unary(&self, op: Unary) -> Self;
    /// Checked binary operation (shape mismatches come back as `Err` with CasADi's message).
    fn try_binary(&self, op: Binary, other: &Self) -> Result<Self>;
    /// `if_else(cond, a, b)`, elementwise; `cond` is nonzero for true. Not smooth in `cond`.
    fn if_else(cond: &Self, if_true: &Self, if_false: &Self) -> Result<Self>;
    /// Stack vertically.
    fn vertcat(parts: &[Self]) -> Result<Self>;
    /// Stack horizontally.
    fn horzcat(parts: &[Self]) -> Result<Self>;
    /// The sub-matrix of rows `r0..r1` and columns `c0..c1`.
    fn block(&self, rows: std::ops::Range<usize>, cols: std::ops::Range<usize>) -> Result<Self>;
    /// The structural nonzeros at `idx` (column-major nonzero order), as a column.
    fn nz(&self, idx: &[usize]) -> Result<Self>;
    /// Reshape (column-major).
    fn reshape(&self, rows: usize, cols: usize) -> Result<Self>;
    /// Jacobian d f / d x (rows: elements of f, columns: elements of x).
    fn jacobian(&self, x: &Self) -> Result<Self>;
    /// Gradient of a scalar f with respect to x (a column).
    fn gradient(&self, x: &Self) -> Result<Self>;
    /// Hessian of a scalar f with respect to x.
    fn hessian(&self, x: &Self) -> Result<Self>;
    /// Replace the symbols `v` by `vdef` in `self`.
    fn substitute(&self, v: &Self, vdef: &Self) -> Result<Self>;
    /// True for a purely symbolic matrix (a valid Function input).
    fn is_symbolic(&self) -> bool;
    /// Does `self` depend on the symbols `x`?
    fn depends_on(&self, x: &Self) -> Result<bool>;
    /// Evaluate a symbol-free expression to dense column-major f64 values.
    fn eval_constant(&self) -> Result<Vec<f64>>;
    /// Structural sparsity pattern.
    fn sparsity(&self) -> Result<Sparsity>;

    // ---- provided methods ----

    /// A 1x1 constant.
    fn constant(value: f64) -> Self {
        Self::from_dense(1, 1, &[value]).expect("a 1x1 constant cannot fail")
    }
    /// A column vector constant.
    fn column(values: &[f64]) -> Self {
        Self::from_dense(values.len(), 1, values).expect("a column constant cannot fail")
    }
    /// Number of rows.
    fn rows(&self) -> usize {
        self.dims().0
    }
    /// Number of columns.
    fn cols(&self) -> usize {
        self.dims().1
    }
    /// Number of elements (rows * cols).
    fn numel(&self) -> usize {
        let (r, c, _) = self.dims();
        r * c
    }
    /// Element `i` of a vector (row or column), as a 1x1 expression.
    fn at(&self, i: usize) -> Result<Self> {
        let (r, c, _) = self.dims();
        if c == 1 && i < r {
            self.block(i..i + 1, 0..1)
        } else if r == 1 && i < c {
            self.block(0..1, i..i + 1)
        } else {
            invalid(format!(
                "element {i} of a {r}x{c} {} matrix is not a vector entry",
                Self::KIND
            ))
        }
    }
    /// The elements of a vector, each as a 1x1 expression.
    fn elements(&self) -> Result<Vec<Self>> {
        (0..self.numel()).map(|i| self.at(i)).collect()
    }
    /// Rows `r0..r1` of a column vector.
    fn rows_range(&self, range: std::ops::Range<usize>) -> Result<Self> {
        let c = self.cols();
        self.block(range, 0..c)
    }
    /// Matrix product.
    fn mtimes(&self, other: &Self) -> Result<Self> {
        self.try_binary(Binary::Mtimes, other)
    }
    /// Transpose.
    fn t(&self) -> Self {
        self.unary_checked(sys::CFFI_TRANSPOSE as i32)
    }
    /// Sum of all elements (1x1).
    fn sum(&self) -> Self {
        self.unary_checked(sys::CFFI_SUM as i32)
    }
    /// Frobenius / Euclidean norm of all elements (1x1).
    fn norm2(&self) -> Self {
        self.unary_checked(sys::CFFI_NORM2 as i32)
    }
    /// Inner product sum(a .* b) (1x1).
    fn dot(&self, other: &Self) -> Result<Self> {
        self.try_binary(Binary::Dot, other)
    }
    /// Elementwise power with a constant exponent.
    fn powf(&self, exponent: f64) -> Self {
        self.binary(Binary::Pow, &Self::constant(exponent))
    }
    /// Elementwise binary operation; panics with CasADi's message on shape mismatch.
    fn binary(&self, op: Binary, other: &Self) -> Self {
        self.try_binary(op, other)
            .unwrap_or_else(|e| panic!("{} {op:?}: {e}", Self::KIND))
    }
    fn exp(&self) -> Self {
        self.unary(Unary::Exp)
    }
    fn ln(&self) -> Self {
        self.unary(Unary::Log)
    }
    fn sqrt(&self) -> Self {
        self.unary(Unary::Sqrt)
    }
    fn sin(&self) -> Self {
        self.unary(Unary::Sin)
    }
    fn cos(&self) -> Self {
        self.unary(Unary::Cos)
    }
    fn tanh(&self) -> Self {
        self.unary(Unary::Tanh)
    }
    fn abs(&self) -> Self {
        self.unary(Unary::Abs)
    }
    fn sq(&self) -> Self {
        self.unary(Unary::Sq)
    }
    fn fmin(&self, other: &Self) -> Self {
        self.binary(Binary::Fmin, other)
    }
    fn fmax(&self, other: &Self) -> Self {
        self.binary(Binary::Fmax, other)
    }
    fn pow(&self, other: &Self) -> Self {
        self.binary(Binary::Pow, other)
    }
    #[doc(hidden)]
    fn unary_checked(&self, code: i32) -> Self;
}

macro_rules! define_expr {
    ($T:ident, $H:ident, $kind:literal, $p:ident) => {
        paste_fns!($T, $H, $kind, $p);
    };
}

// One generator for both families; `$p` names the shim prefix (cffi_sx / cffi_mx).
macro_rules! paste_fns {
    ($T:ident, $H:ident, $kind:literal, $p:ident) => {
        #[doc = concat!("A CasADi ", $kind, " matrix expression (reference-counted handle; not `Send`).")]
        pub struct $T {
            ptr: NonNull<sys::$H>,
            _not_send: PhantomData<*const ()>,
        }

        impl sealed::Raw for $T {
            type Handle = sys::$H;
            fn handle(&self) -> *const sys::$H {
                self.ptr.as_ptr()
            }
            unsafe fn from_handle(p: *mut sys::$H) -> Self {
                $T {
                    ptr: NonNull::new(p).expect("shim returned a null handle with status OK"),
                    _not_send: PhantomData,
                }
            }
            unsafe fn ffi_function(
                name: *const std::os::raw::c_char,
                inputs: *const *const sys::$H,
                input_names: *const *const std::os::raw::c_char,
                n_in: usize,
                outputs: *const *const sys::$H,
                output_names: *const *const std::os::raw::c_char,
                n_out: usize,
                opts: *const sys::cffi_dict,
                out: *mut *mut sys::cffi_function,
            ) -> i32 {
                // Safety: forwarded under the caller's guarantees.
                unsafe {
                    ffi!($p, function)(
                        name, inputs, input_names, n_in, outputs, output_names, n_out, opts, out,
                    )
                }
            }
            unsafe fn ffi_call(
                f: *const sys::cffi_function,
                args: *const *const sys::$H,
                n_args: usize,
                outs: *mut *mut sys::$H,
                n_outs: usize,
            ) -> i32 {
                // Safety: forwarded under the caller's guarantees.
                unsafe { ffi!($p, call)(f, args, n_args, outs, n_outs) }
            }
            unsafe fn ffi_nlpsol(
                name: *const std::os::raw::c_char,
                solver: *const std::os::raw::c_char,
                x: *const sys::$H,
                f: *const sys::$H,
                g: *const sys::$H,
                p: *const sys::$H,
                opts: *const sys::cffi_dict,
                out: *mut *mut sys::cffi_function,
            ) -> i32 {
                // Safety: forwarded under the caller's guarantees.
                unsafe { ffi!($p, nlpsol)(name, solver, x, f, g, p, opts, out) }
            }
            unsafe fn ffi_qpsol(
                name: *const std::os::raw::c_char,
                solver: *const std::os::raw::c_char,
                x: *const sys::$H,
                f: *const sys::$H,
                g: *const sys::$H,
                p: *const sys::$H,
                opts: *const sys::cffi_dict,
                out: *mut *mut sys::cffi_function,
            ) -> i32 {
                // Safety: forwarded under the caller's guarantees.
                unsafe { ffi!($p, qpsol)(name, solver, x, f, g, p, opts, out) }
            }
        }

        impl $T {
            fn wrap_result(status: i32, out: *mut sys::$H) -> Result<Self> {
                check(status)?;
                // Safety: status OK means `out` is a fresh handle we now own.
                Ok(unsafe { <$T as sealed::Raw>::from_handle(out) })
            }
            fn handles(parts: &[$T]) -> Vec<*const sys::$H> {
                parts.iter().map(|p| p.ptr.as_ptr() as *const sys::$H).collect()
            }
        }

        impl Expr for $T {
            const KIND: &'static str = $kind;

            fn sym(name: &str, rows: usize, cols: usize) -> Result<Self> {
                let n = cstring(name)?;
                let mut out = std::ptr::null_mut();
                // Safety: valid C string and out-pointer.
                let s = unsafe { ffi!($p, sym)(n.as_ptr(), rows as i64, cols as i64, &mut out) };
                Self::wrap_result(s, out)
            }
            fn from_dense(rows: usize, cols: usize, data: &[f64]) -> Result<Self> {
                if data.len() != rows * cols {
                    return invalid(format!(
                        "{}: {} values for a {rows}x{cols} matrix",
                        $kind,
                        data.len()
                    ));
                }
                let mut out = std::ptr::null_mut();
                // Safety: data holds rows*cols doubles.
                let s = unsafe {
                    ffi!($p, from_dense)(data.as_ptr(), rows as i64, cols as i64, &mut out)
                };
                Self::wrap_result(s, out)
            }
            fn from_dense_sparse(rows: usize, cols: usize, data: &[f64]) -> Result<Self> {
                if data.len() != rows * cols {
                    return invalid(format!(
                        "{}: {} values for a {rows}x{cols} matrix",
                        $kind,
                        data.len()
                    ));
                }
                let mut out = std::ptr::null_mut();
                // Safety: data holds rows*cols doubles.
                let s = unsafe {
                    ffi!($p, from_dense_sparse)(data.as_ptr(), rows as i64, cols as i64, &mut out)
                };
                Self::wrap_result(s, out)
            }
            fn zeros(rows: usize, cols: usize) -> Result<Self> {
                let mut out = std::ptr::null_mut();
                // Safety: plain out-pointer.
                let s = unsafe { ffi!($p, zeros)(rows as i64, cols as i64, &mut out) };
                Self::wrap_result(s, out)
            }
            fn dims(&self) -> (usize, usize, usize) {
                let (mut r, mut c, mut n) = (0i64, 0i64, 0i64);
                // Safety: self is a live handle; out-pointers are locals.
                let s = unsafe { ffi!($p, size)(self.ptr.as_ptr(), &mut r, &mut c, &mut n) };
                check(s).expect("size query of a live handle cannot fail");
                (r as usize, c as usize, n as usize)
            }
            fn unary(&self, op: Unary) -> Self {
                self.unary_checked(op.code())
            }
            fn unary_checked(&self, code: i32) -> Self {
                let mut out = std::ptr::null_mut();
                // Safety: live handle, out-pointer.
                let s = unsafe { ffi!($p, unary)(code, self.ptr.as_ptr(), &mut out) };
                Self::wrap_result(s, out).unwrap_or_else(|e| panic!("{} unary: {e}", $kind))
            }
            fn try_binary(&self, op: Binary, other: &Self) -> Result<Self> {
                let mut out = std::ptr::null_mut();
                // Safety: live handles, out-pointer.
                let s = unsafe {
                    ffi!($p, binary)(op.code(), self.ptr.as_ptr(), other.ptr.as_ptr(), &mut out)
                };
                Self::wrap_result(s, out)
            }
            fn if_else(cond: &Self, if_true: &Self, if_false: &Self) -> Result<Self> {
                let mut out = std::ptr::null_mut();
                // Safety: live handles, out-pointer.
                let s = unsafe {
                    ffi!($p, if_else)(
                        cond.ptr.as_ptr(),
                        if_true.ptr.as_ptr(),
                        if_false.ptr.as_ptr(),
                        &mut out,
                    )
                };
                Self::wrap_result(s, out)
            }
            fn vertcat(parts: &[Self]) -> Result<Self> {
                let h = Self::handles(parts);
                let mut out = std::ptr::null_mut();
                // Safety: h holds parts.len() live handles.
                let s = unsafe { ffi!($p, vertcat)(h.as_ptr(), h.len(), &mut out) };
                Self::wrap_result(s, out)
            }
            fn horzcat(parts: &[Self]) -> Result<Self> {
                let h = Self::handles(parts);
                let mut out = std::ptr::null_mut();
                // Safety: h holds parts.len() live handles.
                let s = unsafe { ffi!($p, horzcat)(h.as_ptr(), h.len(), &mut out) };
                Self::wrap_result(s, out)
            }
            fn block(
                &self,
                rows: std::ops::Range<usize>,
                cols: std::ops::Range<usize>,
            ) -> Result<Self> {
                let mut out = std::ptr::null_mut();
                // Safety: live handle, out-pointer; bounds are checked by the shim.
                let s = unsafe {
                    ffi!($p, block)(
                        self.ptr.as_ptr(),
                        rows.start as i64,
                        rows.end as i64,
                        cols.start as i64,
                        cols.end as i64,
                        &mut out,
                    )
                };
                Self::wrap_result(s, out)
            }
            fn nz(&self, idx: &[usize]) -> Result<Self> {
                let k: Vec<i64> = idx.iter().map(|&i| i as i64).collect();
                let mut out = std::ptr::null_mut();
                // Safety: k holds idx.len() indices; bounds are checked by the shim.
                let s = unsafe { ffi!($p, nz)(self.ptr.as_ptr(), k.as_ptr(), k.len(), &mut out) };
                Self::wrap_result(s, out)
            }
            fn reshape(&self, rows: usize, cols: usize) -> Result<Self> {
                let mut out = std::ptr::null_mut();
                // Safety: live handle, out-pointer.
                let s = unsafe {
                    ffi!($p, reshape)(self.ptr.as_ptr(), rows as i64, cols as i64, &mut out)
                };
                Self::wrap_result(s, out)
            }
            fn jacobian(&self, x: &Self) -> Result<Self> {
                let mut out = std::ptr::null_mut();
                // Safety: live handles, out-pointer.
                let s = unsafe { ffi!($p, jacobian)(self.ptr.as_ptr(), x.ptr.as_ptr(), &mut out) };
                Self::wrap_result(s, out)
            }
            fn gradient(&self, x: &Self) -> Result<Self> {
                let mut out = std::ptr::null_mut();
                // Safety: live handles, out-pointer.
                let s = unsafe { ffi!($p, gradient)(self.ptr.as_ptr(), x.ptr.as_ptr(), &mut out) };
                Self::wrap_result(s, out)
            }
            fn hessian(&self, x: &Self) -> Result<Self> {
                let mut out = std::ptr::null_mut();
                // Safety: live handles, out-pointer.
                let s = unsafe { ffi!($p, hessian)(self.ptr.as_ptr(), x.ptr.as_ptr(), &mut out) };
                Self::wrap_result(s, out)
            }
            fn substitute(&self, v: &Self, vdef: &Self) -> Result<Self> {
                let mut out = std::ptr::null_mut();
                // Safety: live handles, out-pointer.
                let s = unsafe {
                    ffi!($p, substitute)(
                        self.ptr.as_ptr(),
                        v.ptr.as_ptr(),
                        vdef.ptr.as_ptr(),
                        &mut out,
                    )
                };
                Self::wrap_result(s, out)
            }
            fn is_symbolic(&self) -> bool {
                let mut b = 0i32;
                // Safety: live handle, out-pointer.
                let s = unsafe { ffi!($p, is_symbolic)(self.ptr.as_ptr(), &mut b) };
                check(s).is_ok() && b != 0
            }
            fn depends_on(&self, x: &Self) -> Result<bool> {
                let mut b = 0i32;
                // Safety: live handles, out-pointer.
                let s = unsafe { ffi!($p, depends_on)(self.ptr.as_ptr(), x.ptr.as_ptr(), &mut b) };
                check(s)?;
                Ok(b != 0)
            }
            fn eval_constant(&self) -> Result<Vec<f64>> {
                let mut v = vec![0.0; self.numel()];
                // Safety: v has room for rows*cols doubles (the densified value).
                let s = unsafe { ffi!($p, eval_constant)(self.ptr.as_ptr(), v.as_mut_ptr()) };
                check(s)?;
                Ok(v)
            }
            fn sparsity(&self) -> Result<Sparsity> {
                let (rows, cols, nnz) = self.dims();
                let mut colind = vec![0i64; cols + 1];
                let mut row = vec![0i64; nnz];
                // Safety: buffers sized from the handle's own dimensions.
                let s = unsafe {
                    ffi!($p, sparsity)(self.ptr.as_ptr(), colind.as_mut_ptr(), row.as_mut_ptr())
                };
                check(s)?;
                Ok(Sparsity::from_ccs(rows, cols, colind, row))
            }
        }

        impl Clone for $T {
            fn clone(&self) -> Self {
                let mut out = std::ptr::null_mut();
                // Safety: live handle, out-pointer.
                let s = unsafe { ffi!($p, clone)(self.ptr.as_ptr(), &mut out) };
                Self::wrap_result(s, out).expect("cloning a handle cannot fail")
            }
        }

        impl Drop for $T {
            fn drop(&mut self) {
                // Safety: we own the handle and drop it exactly once.
                unsafe { ffi!($p, free)(self.ptr.as_ptr()) }
            }
        }

        impl std::fmt::Display for $T {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                let mut out: *mut std::os::raw::c_char = std::ptr::null_mut();
                // Safety: live handle; the returned string is ours to free.
                let s = unsafe { ffi!($p, repr)(self.ptr.as_ptr(), &mut out) };
                if check(s).is_err() {
                    return write!(f, "<{} expression>", $kind);
                }
                // Safety: out is a malloc'ed NUL-terminated string.
                let text = unsafe { CStr::from_ptr(out) }.to_string_lossy().into_owned();
                // Safety: release the shim's string exactly once.
                unsafe { sys::cffi_string_free(out) };
                f.write_str(&text)
            }
        }

        impl std::fmt::Debug for $T {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                let (r, c, _) = self.dims();
                write!(f, "{}[{r}x{c}]({})", $kind, self)
            }
        }

        impl From<f64> for $T {
            fn from(v: f64) -> Self {
                <$T as Expr>::constant(v)
            }
        }

        ops_for!($T, Add, add, Add);
        ops_for!($T, Sub, sub, Sub);
        ops_for!($T, Mul, mul, Mul);
        ops_for!($T, Div, div, Div);

        impl std::ops::Neg for $T {
            type Output = $T;
            fn neg(self) -> $T {
                self.unary(Unary::Neg)
            }
        }
        impl std::ops::Neg for &$T {
            type Output = $T;
            fn neg(self) -> $T {
                self.unary(Unary::Neg)
            }
        }
    };
}

macro_rules! ffi {
    (cffi_sx, $name:ident) => {
        paste_ident!(cffi_sx_, $name)
    };
    (cffi_mx, $name:ident) => {
        paste_ident!(cffi_mx_, $name)
    };
}

macro_rules! ops_for {
    ($T:ident, $Tr:ident, $m:ident, $op:ident) => {
        impl std::ops::$Tr<&$T> for &$T {
            type Output = $T;
            fn $m(self, rhs: &$T) -> $T {
                self.binary(Binary::$op, rhs)
            }
        }
        impl std::ops::$Tr<$T> for $T {
            type Output = $T;
            fn $m(self, rhs: $T) -> $T {
                self.binary(Binary::$op, &rhs)
            }
        }
        impl std::ops::$Tr<&$T> for $T {
            type Output = $T;
            fn $m(self, rhs: &$T) -> $T {
                self.binary(Binary::$op, rhs)
            }
        }
        impl std::ops::$Tr<$T> for &$T {
            type Output = $T;
            fn $m(self, rhs: $T) -> $T {
                self.binary(Binary::$op, &rhs)
            }
        }
        impl std::ops::$Tr<f64> for $T {
            type Output = $T;
            fn $m(self, rhs: f64) -> $T {
                self.binary(Binary::$op, &$T::constant(rhs))
            }
        }
        impl std::ops::$Tr<f64> for &$T {
            type Output = $T;
            fn $m(self, rhs: f64) -> $T {
                self.binary(Binary::$op, &$T::constant(rhs))
            }
        }
        impl std::ops::$Tr<$T> for f64 {
            type Output = $T;
            fn $m(self, rhs: $T) -> $T {
                $T::constant(self).binary(Binary::$op, &rhs)
            }
        }
        impl std::ops::$Tr<&$T> for f64 {
            type Output = $T;
            fn $m(self, rhs: &$T) -> $T {
                $T::constant(self).binary(Binary::$op, rhs)
            }
        }
    };
}

use paste_ident_impl::paste_ident;
mod paste_ident_impl {
    // Maps (prefix, name) to the generated binding. Written out instead of using a proc-macro
    // crate, to keep the dependency list short.
    macro_rules! paste_ident {
        (cffi_sx_, sym) => {
            sys::cffi_sx_sym
        };
        (cffi_sx_, from_dense) => {
            sys::cffi_sx_from_dense
        };
        (cffi_sx_, from_dense_sparse) => {
            sys::cffi_sx_from_dense_sparse
        };
        (cffi_sx_, zeros) => {
            sys::cffi_sx_zeros
        };
        (cffi_sx_, clone) => {
            sys::cffi_sx_clone
        };
        (cffi_sx_, free) => {
            sys::cffi_sx_free
        };
        (cffi_sx_, size) => {
            sys::cffi_sx_size
        };
        (cffi_sx_, sparsity) => {
            sys::cffi_sx_sparsity
        };
        (cffi_sx_, unary) => {
            sys::cffi_sx_unary
        };
        (cffi_sx_, binary) => {
            sys::cffi_sx_binary
        };
        (cffi_sx_, if_else) => {
            sys::cffi_sx_if_else
        };
        (cffi_sx_, vertcat) => {
            sys::cffi_sx_vertcat
        };
        (cffi_sx_, horzcat) => {
            sys::cffi_sx_horzcat
        };
        (cffi_sx_, block) => {
            sys::cffi_sx_block
        };
        (cffi_sx_, nz) => {
            sys::cffi_sx_nz
        };
        (cffi_sx_, reshape) => {
            sys::cffi_sx_reshape
        };
        (cffi_sx_, jacobian) => {
            sys::cffi_sx_jacobian
        };
        (cffi_sx_, gradient) => {
            sys::cffi_sx_gradient
        };
        (cffi_sx_, hessian) => {
            sys::cffi_sx_hessian
        };
        (cffi_sx_, substitute) => {
            sys::cffi_sx_substitute
        };
        (cffi_sx_, is_symbolic) => {
            sys::cffi_sx_is_symbolic
        };
        (cffi_sx_, depends_on) => {
            sys::cffi_sx_depends_on
        };
        (cffi_sx_, eval_constant) => {
            sys::cffi_sx_eval_constant
        };
        (cffi_sx_, repr) => {
            sys::cffi_sx_repr
        };
        (cffi_sx_, function) => {
            sys::cffi_sx_function
        };
        (cffi_sx_, call) => {
            sys::cffi_sx_call
        };
        (cffi_sx_, nlpsol) => {
            sys::cffi_sx_nlpsol
        };
        (cffi_sx_, qpsol) => {
            sys::cffi_sx_qpsol
        };
        (cffi_mx_, sym) => {
            sys::cffi_mx_sym
        };
        (cffi_mx_, from_dense) => {
            sys::cffi_mx_from_dense
        };
        (cffi_mx_, from_dense_sparse) => {
            sys::cffi_mx_from_dense_sparse
        };
        (cffi_mx_, zeros) => {
            sys::cffi_mx_zeros
        };
        (cffi_mx_, clone) => {
            sys::cffi_mx_clone
        };
        (cffi_mx_, free) => {
            sys::cffi_mx_free
        };
        (cffi_mx_, size) => {
            sys::cffi_mx_size
        };
        (cffi_mx_, sparsity) => {
            sys::cffi_mx_sparsity
        };
        (cffi_mx_, unary) => {
            sys::cffi_mx_unary
        };
        (cffi_mx_, binary) => {
            sys::cffi_mx_binary
        };
        (cffi_mx_, if_else) => {
            sys::cffi_mx_if_else
        };
        (cffi_mx_, vertcat) => {
            sys::cffi_mx_vertcat
        };
        (cffi_mx_, horzcat) => {
            sys::cffi_mx_horzcat
        };
        (cffi_mx_, block) => {
            sys::cffi_mx_block
        };
        (cffi_mx_, nz) => {
            sys::cffi_mx_nz
        };
        (cffi_mx_, reshape) => {
            sys::cffi_mx_reshape
        };
        (cffi_mx_, jacobian) => {
            sys::cffi_mx_jacobian
        };
        (cffi_mx_, gradient) => {
            sys::cffi_mx_gradient
        };
        (cffi_mx_, hessian) => {
            sys::cffi_mx_hessian
        };
        (cffi_mx_, substitute) => {
            sys::cffi_mx_substitute
        };
        (cffi_mx_, is_symbolic) => {
            sys::cffi_mx_is_symbolic
        };
        (cffi_mx_, depends_on) => {
            sys::cffi_mx_depends_on
        };
        (cffi_mx_, eval_constant) => {
            sys::cffi_mx_eval_constant
        };
        (cffi_mx_, repr) => {
            sys::cffi_mx_repr
        };
        (cffi_mx_, function) => {
            sys::cffi_mx_function
        };
        (cffi_mx_, call) => {
            sys::cffi_mx_call
        };
        (cffi_mx_, nlpsol) => {
            sys::cffi_mx_nlpsol
        };
        (cffi_mx_, qpsol) => {
            sys::cffi_mx_qpsol
        };
    }
    pub(crate) use paste_ident;
}

define_expr!(Sx, cffi_sx, "SX", cffi_sx);
define_expr!(Mx, cffi_mx, "MX", cffi_mx);

/// Call a [`Function`] symbolically (MX graphs: an embedded call; SX: inlined).
pub fn call<E: Expr>(f: &Function, args: &[&E]) -> Result<Vec<E>> {
    let n_in = f.n_in();
    if args.len() != n_in {
        return invalid(format!(
            "function '{}' takes {n_in} inputs, {} given",
            f.name(),
            args.len()
        ));
    }
    let h: Vec<*const E::Handle> = args.iter().map(|a| a.handle()).collect();
    let n_out = f.n_out();
    let mut outs: Vec<*mut E::Handle> = vec![std::ptr::null_mut(); n_out];
    // Safety: h holds live handles; outs has n_out slots filled by the shim on success.
    let s = unsafe { E::ffi_call(f.raw(), h.as_ptr(), h.len(), outs.as_mut_ptr(), n_out) };
    check(s)?;
    // Safety: every slot is a fresh owned handle after a successful call.
    Ok(outs
        .into_iter()
        .map(|p| unsafe { E::from_handle(p) })
        .collect())
}
