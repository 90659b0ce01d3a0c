//! Parameters as a plugin declares them and receives them.

use crate::Kind;
use exohal_core::{DeviceError, ErrorKind};

/// A parameter's value.
#[derive(Clone, Debug, PartialEq)]
pub enum ParamValue {
    /// `true` or `false`.
    Bool(bool),
    /// A 64-bit integer.
    Int(i64),
    /// A finite float.
    Float(f64),
    /// A string.
    Str(String),
    /// Finite floats (a matrix row by row).
    Floats(Vec<f64>),
}

impl ParamValue {
    /// "a boolean", "an integer", "a float" or "a string".
    pub fn type_name(&self) -> &'static str {
        match self {
            ParamValue::Bool(_) => "a boolean",
            ParamValue::Int(_) => "an integer",
            ParamValue::Float(_) => "a float",
            ParamValue::Str(_) => "a string",
            ParamValue::Floats(_) => "an array of numbers",
        }
    }
}

/// One declared parameter: name, default (which gives its type), range for
/// numbers, the kinds it applies to, and a line of documentation.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamDecl {
    /// The profile key.
    pub name: &'static str,
    /// Its default.
    pub default: ParamValue,
    /// Least value, for numbers.
    pub min: f64,
    /// Greatest value, for numbers.
    pub max: f64,
    /// The kinds it applies to; empty means every kind the plugin provides.
    pub kinds: Vec<Kind>,
    /// What it does, with its unit.
    pub doc: &'static str,
}

impl ParamDecl {
    fn new(name: &'static str, default: ParamValue, doc: &'static str) -> Self {
        Self {
            name,
            default,
            min: f64::NEG_INFINITY,
            max: f64::INFINITY,
            kinds: Vec::new(),
            doc,
        }
    }

    /// A float parameter.
    pub fn float(name: &'static str, default: f64, doc: &'static str) -> Self {
        Self::new(name, ParamValue::Float(default), doc)
    }

    /// An integer parameter.
    pub fn int(name: &'static str, default: i64, doc: &'static str) -> Self {
        Self::new(name, ParamValue::Int(default), doc)
    }

    /// A boolean parameter.
    pub fn bool(name: &'static str, default: bool, doc: &'static str) -> Self {
        Self::new(name, ParamValue::Bool(default), doc)
    }

    /// A string parameter.
    pub fn string(name: &'static str, default: &str, doc: &'static str) -> Self {
        Self::new(name, ParamValue::Str(default.to_string()), doc)
    }

    /// An array-of-floats parameter (a profile may write a matrix as an
    /// array of rows; it arrives row by row).
    pub fn floats(name: &'static str, default: &[f64], doc: &'static str) -> Self {
        Self::new(name, ParamValue::Floats(default.to_vec()), doc)
    }

    /// Limits a number (each number of an array) to `[min, max]`.
    pub fn range(mut self, min: f64, max: f64) -> Self {
        self.min = min;
        self.max = max;
        self
    }

    /// Applies it to `kind` only (call again for more kinds).
    pub fn for_kind(mut self, kind: Kind) -> Self {
        self.kinds.push(kind);
        self
    }
}

/// The parameters a device is made with: every declared parameter of its
/// kind, checked by the host against the declaration, defaults filled in.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Params {
    values: Vec<(String, ParamValue)>,
    section: String,
}

impl Params {
    /// Parameters `values` of profile section `section`.
    pub fn new(section: &str, values: Vec<(String, ParamValue)>) -> Self {
        Self {
            values,
            section: section.to_string(),
        }
    }

    /// The value of `name`, if passed.
    pub fn get(&self, name: &str) -> Option<&ParamValue> {
        self.values.iter().find(|(n, _)| n == name).map(|(_, v)| v)
    }

    /// Every parameter, in declaration order.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &ParamValue)> {
        self.values.iter().map(|(n, v)| (n.as_str(), v))
    }

    fn missing(&self, name: &str, expected: &str) -> DeviceError {
        let got = match self.get(name) {
            Some(v) => v.type_name(),
            None => "nothing",
        };
        DeviceError::new(
            ErrorKind::Config,
            format!("{}.{name}: expected {expected}, got {got}", self.section),
        )
    }

    /// The float `name` (an integer is taken as a float).
    pub fn float(&self, name: &str) -> Result<f64, DeviceError> {
        match self.get(name) {
            Some(ParamValue::Float(v)) => Ok(*v),
            Some(ParamValue::Int(v)) => Ok(*v as f64),
            _ => Err(self.missing(name, "a float")),
        }
    }

    /// The integer `name`.
    pub fn int(&self, name: &str) -> Result<i64, DeviceError> {
        match self.get(name) {
            Some(ParamValue::Int(v)) => Ok(*v),
            _ => Err(self.missing(name, "an integer")),
        }
    }

    /// The boolean `name`.
    pub fn bool(&self, name: &str) -> Result<bool, DeviceError> {
        match self.get(name) {
            Some(ParamValue::Bool(v)) => Ok(*v),
            _ => Err(self.missing(name, "a boolean")),
        }
    }

    /// The floats `name`.
    pub fn floats(&self, name: &str) -> Result<&[f64], DeviceError> {
        match self.get(name) {
            Some(ParamValue::Floats(v)) => Ok(v),
            _ => Err(self.missing(name, "an array of numbers")),
        }
    }

    /// The string `name`.
    pub fn str(&self, name: &str) -> Result<&str, DeviceError> {
        match self.get(name) {
            Some(ParamValue::Str(v)) => Ok(v),
            _ => Err(self.missing(name, "a string")),
        }
    }
}
