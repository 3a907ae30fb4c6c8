//! CasADi `Function`: built from symbolic inputs/outputs, evaluated numerically on nonzeros,
//! differentiated, mapped, called symbolically, saved and loaded.
use std::ffi::CStr;
use std::os::raw::c_char;
use std::path::Path;
use std::ptr::NonNull;

use crate::error::{check, invalid, Result};
use crate::expr::{cstring, Expr};
use crate::options::Options;
use crate::sparsity::Sparsity;
use crate::sys;

/// A CasADi Function handle. Input/output shapes are cached at construction.
pub struct Function {
    ptr: NonNull<sys::cffi_function>,
    name: String,
    nnz_in: Vec<usize>,
    nnz_out: Vec<usize>,
    _not_send: std::marker::PhantomData<*const ()>,
}

pub(crate) fn take_string(status: i32, p: *mut c_char) -> Result<String> {
    check(status)?;
    // Safety: on success p is a malloc'ed NUL-terminated string owned by us.
    let s = unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned();
    // Safety: free the shim's string exactly once.
    unsafe { sys::cffi_string_free(p) };
    Ok(s)
}

impl Function {
    /// Take ownership of a fresh handle returned with status OK.
    pub(crate) fn from_status(status: i32, p: *mut sys::cffi_function) -> Result<Function> {
        check(status)?;
        let ptr = NonNull::new(p).expect("shim returned a null function with status OK");
        let mut f = Function {
            ptr,
            name: String::new(),
            nnz_in: vec![],
            nnz_out: vec![],
            _not_send: std::marker::PhantomData,
        };
        let mut n = 0i64;
        let mut np: *mut c_char = std::ptr::null_mut();
        // Safety: live handle, out-pointer.
        f.name = take_string(unsafe { sys::cffi_function_name(f.raw(), &mut np) }, np)?;
        // Safety: live handle, out-pointer.
        check(unsafe { sys::cffi_function_n_in(f.raw(), &mut n) })?;
        f.nnz_in = (0..n as usize)
            .map(|i| f.query_size(i, true).map(|s| s.2))
            .collect::<Result<_>>()?;
        // Safety: live handle, out-pointer.
        check(unsafe { sys::cffi_function_n_out(f.raw(), &mut n) })?;
        f.nnz_out = (0..n as usize)
            .map(|i| f.query_size(i, false).map(|s| s.2))
            .collect::<Result<_>>()?;
        Ok(f)
    }

    /// CasADi's ODE integrator `plugin` ("cvodes", "idas", ...) for dx/dt = ode(x, p) from
    /// t0, reporting x at every time of `tout`: inputs `x0`, `p`; output `xf` (nx x len(tout)).
    #[allow(clippy::too_many_arguments)]
    pub fn integrator(
        name: &str,
        plugin: &str,
        x: &crate::Sx,
        p: &crate::Sx,
        ode: &crate::Sx,
        t0: f64,
        tout: &[f64],
        options: &Options,
    ) -> Result<Function> {
        use crate::expr::sealed::Raw;
        if tout.is_empty() {
            return invalid("integrator: no output times".to_string());
        }
        let cname = cstring(name)?;
        let cplugin = cstring(plugin)?;
        let raw = options.to_raw()?;
        let mut out = std::ptr::null_mut();
        // Safety: live handles, strings and dict outlive the call, tout has tout.len() doubles.
        let s = unsafe {
            sys::cffi_sx_integrator(
                cname.as_ptr(),
                cplugin.as_ptr(),
                x.handle(),
                p.handle(),
                ode.handle(),
                t0,
                tout.as_ptr(),
                tout.len(),
                raw.as_ptr(),
                &mut out,
            )
        };
        Function::from_status(s, out)
    }

    pub(crate) fn raw(&self) -> *const sys::cffi_function {
        self.ptr.as_ptr()
    }

    /// Build `name(inputs) -> outputs` from symbolic expressions (all SX or all MX).
    /// Inputs must be purely symbolic; names must be unique.
    pub fn new<E: Expr>(name: &str, inputs: &[(&str, &E)], outputs: &[(&str, &E)]) -> Result<Self> {
        Self::with_options(name, inputs, outputs, &Options::new())
    }

    /// [`Function::new`] with CasADi Function options (e.g. `"cse" => true`).
    pub fn with_options<E: Expr>(
        name: &str,
        inputs: &[(&str, &E)],
        outputs: &[(&str, &E)],
        opts: &Options,
    ) -> Result<Self> {
        let cname = cstring(name)?;
        let in_names: Vec<_> = inputs
            .iter()
            .map(|(n, _)| cstring(n))
            .collect::<Result<_>>()?;
        let out_names: Vec<_> = outputs
            .iter()
            .map(|(n, _)| cstring(n))
            .collect::<Result<_>>()?;
        let in_np: Vec<*const c_char> = in_names.iter().map(|c| c.as_ptr()).collect();
        let out_np: Vec<*const c_char> = out_names.iter().map(|c| c.as_ptr()).collect();
        let in_h: Vec<*const E::Handle> = inputs.iter().map(|(_, e)| e.handle()).collect();
        let out_h: Vec<*const E::Handle> = outputs.iter().map(|(_, e)| e.handle()).collect();
        let raw_opts = opts.to_raw()?;
        let mut out = std::ptr::null_mut();
        // Safety: every array holds as many valid pointers as its length argument says; the
        // strings and handles outlive the call.
        let s = unsafe {
            E::ffi_function(
                cname.as_ptr(),
                in_h.as_ptr(),
                in_np.as_ptr(),
                in_h.len(),
                out_h.as_ptr(),
                out_np.as_ptr(),
                out_h.len(),
                raw_opts.as_ptr(),
                &mut out,
            )
        };
        Function::from_status(s, out)
    }

    pub fn name(&self) -> &str {
        &self.name
    }
    pub fn n_in(&self) -> usize {
        self.nnz_in.len()
    }
    pub fn n_out(&self) -> usize {
        self.nnz_out.len()
    }
    /// Structural nonzeros of input `i` (the length `eval` expects).
    pub fn nnz_in(&self, i: usize) -> usize {
        self.nnz_in[i]
    }
    /// Structural nonzeros of output `i` (the length `eval` returns).
    pub fn nnz_out(&self, i: usize) -> usize {
        self.nnz_out[i]
    }

    fn query_size(&self, i: usize, input: bool) -> Result<(usize, usize, usize)> {
        let (mut r, mut c, mut n) = (0i64, 0i64, 0i64);
        // Safety: live handle, out-pointers; the index is checked by the shim.
        let s = unsafe {
            if input {
                sys::cffi_function_size_in(self.raw(), i as i64, &mut r, &mut c, &mut n)
            } else {
                sys::cffi_function_size_out(self.raw(), i as i64, &mut r, &mut c, &mut n)
            }
        };
        check(s)?;
        Ok((r as usize, c as usize, n as usize))
    }

    /// (rows, cols, nnz) of input `i`.
    pub fn size_in(&self, i: usize) -> Result<(usize, usize, usize)> {
        self.query_size(i, true)
    }
    /// (rows, cols, nnz) of output `i`.
    pub fn size_out(&self, i: usize) -> Result<(usize, usize, usize)> {
        self.query_size(i, false)
    }

    fn query_name(&self, i: usize, input: bool) -> Result<String> {
        let mut p: *mut c_char = std::ptr::null_mut();
        // Safety: live handle, out-pointer; index checked by CasADi (throws -> status).
        let s = unsafe {
            if input {
                sys::cffi_function_name_in(self.raw(), i as i64, &mut p)
            } else {
                sys::cffi_function_name_out(self.raw(), i as i64, &mut p)
            }
        };
        take_string(s, p)
    }
    pub fn name_in(&self, i: usize) -> Result<String> {
        self.query_name(i, true)
    }
    pub fn name_out(&self, i: usize) -> Result<String> {
        self.query_name(i, false)
    }
    /// Index of the input called `name`.
    pub fn index_in(&self, name: &str) -> Result<usize> {
        for i in 0..self.n_in() {
            if self.name_in(i)? == name {
                return Ok(i);
            }
        }
        invalid(format!("function '{}' has no input '{name}'", self.name))
    }
    /// Index of the output called `name`.
    pub fn index_out(&self, name: &str) -> Result<usize> {
        for i in 0..self.n_out() {
            if self.name_out(i)? == name {
                return Ok(i);
            }
        }
        invalid(format!("function '{}' has no output '{name}'", self.name))
    }

    fn query_sparsity(&self, i: usize, input: bool) -> Result<Sparsity> {
        let (rows, cols, nnz) = self.query_size(i, input)?;
        let mut colind = vec![0i64; cols + 1];
        let mut row = vec![0i64; nnz];
        // Safety: buffers sized from the same input/output's dimensions.
        let s = unsafe {
            if input {
                sys::cffi_function_sparsity_in(
                    self.raw(),
                    i as i64,
                    colind.as_mut_ptr(),
                    row.as_mut_ptr(),
                )
            } else {
                sys::cffi_function_sparsity_out(
                    self.raw(),
                    i as i64,
                    colind.as_mut_ptr(),
                    row.as_mut_ptr(),
                )
            }
        };
        check(s)?;
        Ok(Sparsity::from_ccs(rows, cols, colind, row))
    }
    pub fn sparsity_in(&self, i: usize) -> Result<Sparsity> {
        self.query_sparsity(i, true)
    }
    pub fn sparsity_out(&self, i: usize) -> Result<Sparsity> {
        self.query_sparsity(i, false)
    }

    /// Evaluate numerically. `args[i]` holds the nonzeros of input i (dense column-major for a
    /// dense input); the result holds the nonzeros of every output.
    pub fn eval(&self, args: &[&[f64]]) -> Result<Vec<Vec<f64>>> {
        let mut res: Vec<Vec<f64>> = self.nnz_out.iter().map(|&n| vec![0.0; n]).collect();
        {
            let mut slots: Vec<&mut [f64]> = res.iter_mut().map(|v| v.as_mut_slice()).collect();
            self.eval_into(args, &mut slots)?;
        }
        Ok(res)
    }

    /// Allocation-free evaluation into caller buffers (lengths must equal the nonzero counts).
    pub fn eval_into(&self, args: &[&[f64]], res: &mut [&mut [f64]]) -> Result<()> {
        if args.len() != self.n_in() {
            return invalid(format!(
                "function '{}' takes {} inputs, {} given",
                self.name,
                self.n_in(),
                args.len()
            ));
        }
        if res.len() != self.n_out() {
            return invalid(format!(
                "function '{}' has {} outputs, {} result buffers given",
                self.name,
                self.n_out(),
                res.len()
            ));
        }
        for (i, a) in args.iter().enumerate() {
            if a.len() != self.nnz_in[i] {
                return invalid(format!(
                    "function '{}' input {i}: {} values given, {} expected",
                    self.name,
                    a.len(),
                    self.nnz_in[i]
                ));
            }
        }
        for (i, r) in res.iter().enumerate() {
            if r.len() != self.nnz_out[i] {
                return invalid(format!(
                    "function '{}' output {i}: buffer of {} for {} values",
                    self.name,
                    r.len(),
                    self.nnz_out[i]
                ));
            }
        }
        let ap: Vec<*const f64> = args.iter().map(|a| a.as_ptr()).collect();
        let rp: Vec<*mut f64> = res.iter_mut().map(|r| r.as_mut_ptr()).collect();
        // Safety: lengths were checked against the Function's nonzero counts above.
        let s = unsafe {
            sys::cffi_function_eval(self.raw(), ap.as_ptr(), ap.len(), rp.as_ptr(), rp.len())
        };
        check(s)
    }

    /// CasADi's Jacobian Function: inputs (inputs..., outputs...), outputs jac_<out>_<in>.
    pub fn jacobian(&self) -> Result<Function> {
        let mut out = std::ptr::null_mut();
        // Safety: live handle, out-pointer.
        let s = unsafe { sys::cffi_function_jacobian(self.raw(), &mut out) };
        Function::from_status(s, out)
    }

    /// Expand an MX Function into an SX one (faster evaluation, larger graph).
    pub fn expand(&self) -> Result<Function> {
        let mut out = std::ptr::null_mut();
        // Safety: live handle, out-pointer.
        let s = unsafe { sys::cffi_function_expand(self.raw(), &mut out) };
        Function::from_status(s, out)
    }

    /// `n` parallel evaluations, inputs and outputs stacked horizontally. `parallelization` is
    /// "serial", "unroll", "inline", "thread" or "openmp".
    pub fn map(&self, n: usize, parallelization: &str) -> Result<Function> {
        let p = cstring(parallelization)?;
        let mut out = std::ptr::null_mut();
        // Safety: live handle, valid C string, out-pointer.
        let s = unsafe { sys::cffi_function_map(self.raw(), n as i64, p.as_ptr(), &mut out) };
        Function::from_status(s, out)
    }

    /// Symbolic call (an MX call node, or inlined for SX).
    pub fn call<E: Expr>(&self, args: &[&E]) -> Result<Vec<E>> {
        crate::expr::call(self, args)
    }

    /// The C code of `functions` in one file (CasADi's `CodeGenerator`, each function under
    /// its own name), for a shared library that [`Function::external`] loads.
    pub fn generate_code(functions: &[&Function], name: &str) -> Result<String> {
        let cname = cstring(name)?;
        let raws: Vec<*const sys::cffi_function> =
            functions.iter().map(|f| f.raw() as *const _).collect();
        let mut out = std::ptr::null_mut();
        // Safety: live handles for the call, NUL-terminated name, out-pointer.
        let s = unsafe {
            sys::cffi_function_codegen(raws.as_ptr(), raws.len(), cname.as_ptr(), &mut out)
        };
        take_string(s, out)
    }

    /// `external(name, library)`: the function `name` of a shared library compiled from
    /// [`Function::generate_code`].
    pub fn external(name: &str, library: &Path) -> Result<Function> {
        let cname = cstring(name)?;
        let clib = cstring(&library.to_string_lossy())?;
        let mut out = std::ptr::null_mut();
        // Safety: NUL-terminated strings that outlive the call, out-pointer.
        let s = unsafe { sys::cffi_external(cname.as_ptr(), clib.as_ptr(), &mut out) };
        Function::from_status(s, out)
    }

    /// Save with CasADi serialization (binary-safe text file).
    pub fn save(&self, path: &Path) -> Result<()> {
        let p = cstring(&path.to_string_lossy())?;
        // Safety: live handle, valid C string.
        check(unsafe { sys::cffi_function_save(self.raw(), p.as_ptr()) })
    }

    /// Load a Function saved by [`Function::save`] (or by CasADi in any language).
    pub fn load(path: &Path) -> Result<Function> {
        let p = cstring(&path.to_string_lossy())?;
        let mut out = std::ptr::null_mut();
        // Safety: valid C string, out-pointer.
        let s = unsafe { sys::cffi_function_load(p.as_ptr(), &mut out) };
        Function::from_status(s, out)
    }

    /// Statistics of the last evaluation (for an NLP solver: return_status, iter_count, timings).
    pub fn stats(&self) -> Result<serde_json::Value> {
        let mut p: *mut c_char = std::ptr::null_mut();
        // Safety: live handle, out-pointer.
        let text = take_string(
            unsafe { sys::cffi_function_stats_json(self.raw(), &mut p) },
            p,
        )?;
        serde_json::from_str(&text).map_err(|e| {
            crate::Error::Invalid(format!("stats of '{}' are not valid JSON: {e}", self.name))
        })
    }
}

impl Clone for Function {
    fn clone(&self) -> Self {
        let mut out = std::ptr::null_mut();
        // Safety: live handle, out-pointer.
        let s = unsafe { sys::cffi_function_clone(self.raw(), &mut out) };
        check(s).expect("cloning a Function handle cannot fail");
        Function {
            ptr: NonNull::new(out).expect("non-null clone"),
            name: self.name.clone(),
            nnz_in: self.nnz_in.clone(),
            nnz_out: self.nnz_out.clone(),
            _not_send: std::marker::PhantomData,
        }
    }
}

impl Drop for Function {
    fn drop(&mut self) {
        // Safety: we own the handle and free it exactly once.
        unsafe { sys::cffi_function_free(self.ptr.as_ptr()) }
    }
}

impl std::fmt::Display for Function {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut p: *mut c_char = std::ptr::null_mut();
        // Safety: live handle, out-pointer.
        match take_string(unsafe { sys::cffi_function_repr(self.raw(), &mut p) }, p) {
            Ok(s) => f.write_str(&s),
            Err(_) => write!(f, "Function({})", self.name),
        }
    }
}

impl std::fmt::Debug for Function {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{self}")
    }
}
