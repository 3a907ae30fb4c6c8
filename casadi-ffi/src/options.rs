//! Option dictionaries for Functions and solvers (CasADi `Dict`), e.g. `"ipopt.tol" => 1e-8`.
use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::error::{check, Error, Result};
use crate::expr::cstring;
use crate::sys;

/// One option value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum OptValue {
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    FloatVec(Vec<f64>),
    BoolVec(Vec<bool>),
    IntVec(Vec<i64>),
    StrVec(Vec<String>),
    Dict(Options),
}

impl From<bool> for OptValue {
    fn from(v: bool) -> Self {
        OptValue::Bool(v)
    }
}
impl From<i64> for OptValue {
    fn from(v: i64) -> Self {
        OptValue::Int(v)
    }
}
impl From<i32> for OptValue {
    fn from(v: i32) -> Self {
        OptValue::Int(v as i64)
    }
}
impl From<usize> for OptValue {
    fn from(v: usize) -> Self {
        OptValue::Int(v as i64)
    }
}
impl From<f64> for OptValue {
    fn from(v: f64) -> Self {
        OptValue::Float(v)
    }
}
impl From<&str> for OptValue {
    fn from(v: &str) -> Self {
        OptValue::Str(v.to_string())
    }
}
impl From<String> for OptValue {
    fn from(v: String) -> Self {
        OptValue::Str(v)
    }
}
impl From<Vec<f64>> for OptValue {
    fn from(v: Vec<f64>) -> Self {
        OptValue::FloatVec(v)
    }
}
impl From<Vec<bool>> for OptValue {
    fn from(v: Vec<bool>) -> Self {
        OptValue::BoolVec(v)
    }
}
impl From<Vec<String>> for OptValue {
    fn from(v: Vec<String>) -> Self {
        OptValue::StrVec(v)
    }
}
impl From<Vec<i64>> for OptValue {
    fn from(v: Vec<i64>) -> Self {
        OptValue::IntVec(v)
    }
}

impl From<Options> for OptValue {
    fn from(v: Options) -> Self {
        OptValue::Dict(v)
    }
}

/// An ordered option dictionary; serialisable so results files can record the exact options.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Options(pub BTreeMap<String, OptValue>);

impl Options {
    pub fn new() -> Self {
        Self::default()
    }
    /// Builder-style insert (replaces an existing key).
    pub fn set(mut self, key: &str, value: impl Into<OptValue>) -> Self {
        self.0.insert(key.to_string(), value.into());
        self
    }
    /// In-place insert.
    pub fn insert(&mut self, key: &str, value: impl Into<OptValue>) {
        self.0.insert(key.to_string(), value.into());
    }
    pub fn get(&self, key: &str) -> Option<&OptValue> {
        self.0.get(key)
    }
    /// Merge `other` into `self` (other's keys win).
    pub fn merged(mut self, other: &Options) -> Self {
        for (k, v) in &other.0 {
            self.0.insert(k.clone(), v.clone());
        }
        self
    }
    pub(crate) fn to_raw(&self) -> Result<RawDict> {
        // Safety: cffi_dict_new has no preconditions; null means allocation failure.
        let p = unsafe { sys::cffi_dict_new() };
        let d = RawDict(
            std::ptr::NonNull::new(p).ok_or_else(|| Error::Casadi("out of memory".into()))?,
        );
        for (k, v) in &self.0 {
            let key = cstring(k)?;
            let dp = d.0.as_ptr();
            // Safety: dp is a live dict; key and values are valid for the call.
            let s = unsafe {
                match v {
                    OptValue::Bool(b) => sys::cffi_dict_set_bool(dp, key.as_ptr(), *b as i32),
                    OptValue::Int(i) => sys::cffi_dict_set_int(dp, key.as_ptr(), *i),
                    OptValue::Float(x) => sys::cffi_dict_set_double(dp, key.as_ptr(), *x),
                    OptValue::Str(s) => {
                        let val = cstring(s)?;
                        sys::cffi_dict_set_string(dp, key.as_ptr(), val.as_ptr())
                    }
                    OptValue::FloatVec(xs) => {
                        sys::cffi_dict_set_double_vector(dp, key.as_ptr(), xs.as_ptr(), xs.len())
                    }
                    OptValue::IntVec(xs) => {
                        sys::cffi_dict_set_int_vector(dp, key.as_ptr(), xs.as_ptr(), xs.len())
                    }
                    OptValue::BoolVec(bs) => {
                        let ints: Vec<i32> = bs.iter().map(|&b| b as i32).collect();
                        sys::cffi_dict_set_bool_vector(dp, key.as_ptr(), ints.as_ptr(), ints.len())
                    }
                    OptValue::StrVec(items) => {
                        let owned: Vec<_> =
                            items.iter().map(|v| cstring(v)).collect::<Result<_>>()?;
                        let ptrs: Vec<*const std::ffi::c_char> =
                            owned.iter().map(|c| c.as_ptr()).collect();
                        sys::cffi_dict_set_string_vector(
                            dp,
                            key.as_ptr(),
                            ptrs.as_ptr(),
                            ptrs.len(),
                        )
                    }
                    OptValue::Dict(sub) => {
                        let raw = sub.to_raw()?;
                        sys::cffi_dict_set_dict(dp, key.as_ptr(), raw.0.as_ptr())
                    }
                }
            };
            check(s)?;
        }
        Ok(d)
    }
}

/// Owned shim dictionary, freed on drop.
pub(crate) struct RawDict(std::ptr::NonNull<sys::cffi_dict>);

impl RawDict {
    pub(crate) fn as_ptr(&self) -> *const sys::cffi_dict {
        self.0.as_ptr()
    }
}

impl Drop for RawDict {
    fn drop(&mut self) {
        // Safety: we own the dict and free it exactly once.
        unsafe { sys::cffi_dict_free(self.0.as_ptr()) }
    }
}
