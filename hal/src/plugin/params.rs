//! The parameter contract every plugin, built in or loaded from a library,
//! is held to: a [`ParamSchema`] declares a device kind's parameters once
//! (key, type, default, range or choices, a line of documentation), the
//! host checks a profile section against it before any plugin code sees the
//! section ([`ParamSchema::check`]), and what is wrong comes back as one
//! typed [`ParamError`]: the key, what was expected and what was found. The
//! profile adds the file and the line (`crate::profile::ProfileError`).
//!
//! A built-in plugin keeps its typed configuration (a serde struct): its
//! schema is read off that struct's `Default` ([`ParamSchema::from_defaults`],
//! so names, types and defaults are written once, in the struct) and adds
//! what a type cannot say, ranges and choices. A library declares
//! `exohal_plugin::ParamDecl`s, which the loader turns into the same schema.
//! A leaf of hal: it builds on nothing else in the crate.

use std::fmt;

/// What was wrong with one parameter: its key in the section (`rate_hz`,
/// `emulator.faults.0`), what was expected and what was found.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{}expected {expected}, found {found}", key_prefix(.key))]
pub struct ParamError {
    /// The key in the section, dotted; empty for the section as a whole.
    pub key: String,
    /// What the key takes (`a number in [1, 100]`).
    pub expected: String,
    /// What it held (`250`, `a string ("fast")`, `nothing`).
    pub found: String,
}

fn key_prefix(key: &str) -> String {
    if key.is_empty() {
        String::new()
    } else {
        format!("{key}: ")
    }
}

impl ParamError {
    /// `key` expected `expected`, found `found`.
    pub fn new(
        key: impl Into<String>,
        expected: impl Into<String>,
        found: impl fmt::Display,
    ) -> Self {
        Self {
            key: key.into(),
            expected: expected.into(),
            found: found.to_string(),
        }
    }

    /// The same error for a key one table down (`mount` + `pitch_deg`).
    pub fn under(mut self, table: &str) -> Self {
        self.key = if self.key.is_empty() {
            table.to_string()
        } else {
            format!("{table}.{}", self.key)
        };
        self
    }
}

/// A parameter's type.
#[derive(Clone, Debug, PartialEq)]
pub enum ParamType {
    /// `true` or `false`.
    Bool,
    /// An integer.
    Int,
    /// A finite number (an integer is taken as a number).
    Float,
    /// A string.
    Str,
    /// One of these strings.
    Choice(Vec<String>),
    /// An array of elements of one type.
    Array(Box<ParamType>),
    /// An array of numbers, or of rows of numbers (a matrix, as a library
    /// plugin's `floats` parameter takes it).
    Numbers,
    /// A table the plugin reads itself.
    Table,
    /// Anything (what a default cannot tell: an empty array).
    Any,
}

impl ParamType {
    /// An array of numbers.
    pub fn floats() -> Self {
        ParamType::Array(Box::new(ParamType::Float))
    }

    /// An array of strings.
    pub fn strings() -> Self {
        ParamType::Array(Box::new(ParamType::Str))
    }

    /// One of `choices`.
    pub fn choice(choices: &[&str]) -> Self {
        ParamType::Choice(choices.iter().map(|c| c.to_string()).collect())
    }

    /// The type a default value gives.
    fn of(value: &toml::Value) -> Self {
        match value {
            toml::Value::Boolean(_) => ParamType::Bool,
            toml::Value::Integer(_) => ParamType::Int,
            toml::Value::Float(_) => ParamType::Float,
            toml::Value::String(_) | toml::Value::Datetime(_) => ParamType::Str,
            toml::Value::Array(a) => {
                let element = a.first().map(ParamType::of).unwrap_or(ParamType::Any);
                // [1, 2.5] is an array of numbers.
                let element = if a.iter().all(|v| v.is_integer() || v.is_float())
                    && a.iter().any(|v| v.is_float())
                {
                    ParamType::Float
                } else {
                    element
                };
                ParamType::Array(Box::new(element))
            }
            toml::Value::Table(_) => ParamType::Table,
        }
    }

    /// Its values, as an array's elements are named: "numbers".
    fn plural(&self) -> String {
        match self {
            ParamType::Bool => "booleans".into(),
            ParamType::Int => "integers".into(),
            ParamType::Float => "numbers".into(),
            ParamType::Str => "strings".into(),
            ParamType::Choice(_) => format!("strings, each {}", self.describe()),
            ParamType::Array(e) => format!("arrays of {}", e.plural()),
            ParamType::Numbers => "arrays of numbers".into(),
            ParamType::Table => "tables".into(),
            ParamType::Any => "values".into(),
        }
    }

    /// How an error names it: "a boolean", "an array of numbers".
    pub fn describe(&self) -> String {
        match self {
            ParamType::Bool => "a boolean".into(),
            ParamType::Int => "an integer".into(),
            ParamType::Float => "a number".into(),
            ParamType::Str => "a string".into(),
            ParamType::Choice(c) => format!(
                "one of {}",
                c.iter()
                    .map(|c| format!("{c:?}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            ParamType::Array(e) => match e.as_ref() {
                ParamType::Any => "an array".into(),
                e => format!("an array of {}", e.plural()),
            },
            ParamType::Numbers => "an array of numbers (or of rows of numbers)".into(),
            ParamType::Table => "a table".into(),
            ParamType::Any => "a value".into(),
        }
    }
}

/// How an error shows a value it found: its type and, for a short one, the
/// value (`a string ("fast")`, `250`).
pub fn describe_value(value: &toml::Value) -> String {
    match value {
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(x) => x.to_string(),
        toml::Value::Boolean(b) => b.to_string(),
        toml::Value::String(s) if s.len() <= 64 => format!("a string ({s:?})"),
        toml::Value::String(_) => "a string".into(),
        toml::Value::Datetime(d) => format!("a date ({d})"),
        toml::Value::Array(a) => format!("an array of {} values", a.len()),
        toml::Value::Table(_) => "a table".into(),
    }
}

/// One declared parameter.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamSpec {
    /// Its key in the section, dotted for a key in a sub-table
    /// (`emulator.faults`).
    pub key: String,
    /// Its type.
    pub ty: ParamType,
    /// Its default; `None` for a parameter that is absent unless given.
    pub default: Option<toml::Value>,
    /// Least value of a number (of each number of an array).
    pub min: f64,
    /// Greatest value of a number (of each number of an array).
    pub max: f64,
    /// What it does, with its unit.
    pub doc: String,
}

impl ParamSpec {
    /// A parameter `key` of type `ty` with `default`.
    pub fn new(key: impl Into<String>, ty: ParamType, default: Option<toml::Value>) -> Self {
        Self {
            key: key.into(),
            ty,
            default,
            min: f64::NEG_INFINITY,
            max: f64::INFINITY,
            doc: String::new(),
        }
    }

    /// Checks `value` for it.
    pub fn check(&self, value: &toml::Value) -> Result<(), ParamError> {
        check_value(self, &self.ty, &self.key, value)
    }

    /// What it expects, for errors: its type and range.
    pub fn expected(&self) -> String {
        self.expected_of(&self.ty)
    }

    /// What it expects of a value of type `ty` (its own, or its elements'),
    /// with its range.
    fn expected_of(&self, ty: &ParamType) -> String {
        let ty = ty.describe();
        let (min, max) = (number(self.min), number(self.max));
        match (self.min.is_finite(), self.max.is_finite()) {
            (true, true) => format!("{ty} in [{min}, {max}]"),
            (true, false) => format!("{ty} >= {min}"),
            (false, true) => format!("{ty} <= {max}"),
            (false, false) => ty,
        }
    }
}

/// A range's bound as people write it: `90`, `0.1`, `0.333333` (not
/// `0.3333333333333333`).
fn number(x: f64) -> String {
    let full = x.to_string();
    let rounded = format!("{x:.6}");
    let short = rounded.trim_end_matches('0').trim_end_matches('.');
    // Shorter, and not a small bound rounded to nothing.
    let keeps_it = short.parse::<f64>().is_ok_and(|s| s != 0.0 || x == 0.0);
    if short.len() < full.len() && keeps_it {
        short.to_string()
    } else {
        full
    }
}

/// A device kind's parameters, declared once: what `exohal plugins list`
/// shows, what the host checks a section against, and the defaults the
/// resolved profile is filled with.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ParamSchema {
    specs: Vec<ParamSpec>,
}

impl ParamSchema {
    /// No parameters.
    pub fn new() -> Self {
        Self::default()
    }

    /// The parameters a typed configuration's defaults give, serialized to
    /// a TOML table (`crate::plugin::default_params`): every key, nested
    /// tables as dotted keys, each typed by its default.
    pub fn from_defaults(defaults: &toml::Table) -> Self {
        fn walk(prefix: &str, table: &toml::Table, specs: &mut Vec<ParamSpec>) {
            for (k, v) in table {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                match v {
                    toml::Value::Table(t) if !t.is_empty() => walk(&key, t, specs),
                    v => specs.push(ParamSpec::new(key, ParamType::of(v), Some(v.clone()))),
                }
            }
        }
        let mut specs = Vec::new();
        walk("", defaults, &mut specs);
        Self { specs }
    }

    /// Adds (or replaces) `spec`.
    pub fn with(mut self, spec: ParamSpec) -> Self {
        match self.specs.iter_mut().find(|s| s.key == spec.key) {
            Some(s) => *s = spec,
            None => self.specs.push(spec),
        }
        self
    }

    /// Declares `key`, absent unless given, of type `ty`.
    pub fn optional(self, key: &str, ty: ParamType, doc: &str) -> Self {
        let mut spec = ParamSpec::new(key, ty, None);
        spec.doc = doc.into();
        self.with(spec)
    }

    fn spec_mut(&mut self, key: &str) -> &mut ParamSpec {
        let at = self.specs.iter().position(|s| s.key == key);
        let at = at.unwrap_or_else(|| {
            self.specs.push(ParamSpec::new(key, ParamType::Any, None));
            self.specs.len() - 1
        });
        &mut self.specs[at]
    }

    /// Limits number `key` (each number of array `key`) to `[min, max]`.
    pub fn range(mut self, key: &str, min: f64, max: f64) -> Self {
        let spec = self.spec_mut(key);
        spec.min = min;
        spec.max = max;
        self
    }

    /// Limits string `key` (each string of array `key`) to `choices`.
    pub fn choices(mut self, key: &str, choices: &[&str]) -> Self {
        let spec = self.spec_mut(key);
        spec.ty = match &spec.ty {
            ParamType::Array(_) => ParamType::Array(Box::new(ParamType::choice(choices))),
            _ => ParamType::choice(choices),
        };
        self
    }

    /// Sets the type of `key` (where its default cannot tell it: an empty
    /// array).
    pub fn typed(mut self, key: &str, ty: ParamType) -> Self {
        self.spec_mut(key).ty = ty;
        self
    }

    /// Declares `key` a table the plugin reads itself (its keys are not
    /// the schema's: a map of device controls), with its default.
    pub fn table(mut self, key: &str) -> Self {
        let nested = format!("{key}.");
        let mut default = toml::Table::new();
        for spec in self.specs.iter().filter(|s| s.key.starts_with(&nested)) {
            if let Some(value) = &spec.default {
                default.insert(spec.key[nested.len()..].to_string(), value.clone());
            }
        }
        self.specs.retain(|s| !s.key.starts_with(&nested));
        self.with(ParamSpec::new(
            key,
            ParamType::Table,
            Some(toml::Value::Table(default)),
        ))
    }

    /// Documents `key`.
    pub fn doc(mut self, key: &str, doc: &str) -> Self {
        self.spec_mut(key).doc = doc.into();
        self
    }

    /// Every parameter, in declaration order.
    pub fn specs(&self) -> &[ParamSpec] {
        &self.specs
    }

    /// The parameter `key`.
    pub fn get(&self, key: &str) -> Option<&ParamSpec> {
        self.specs.iter().find(|s| s.key == key)
    }

    /// The defaults as a table, sub-tables nested again.
    pub fn defaults(&self) -> toml::Table {
        let mut out = toml::Table::new();
        for spec in &self.specs {
            let Some(default) = &spec.default else {
                continue;
            };
            let mut parts: Vec<&str> = spec.key.split('.').collect();
            let last = parts.pop().unwrap_or_default();
            let mut table = &mut out;
            for part in parts {
                let entry = table
                    .entry(part.to_string())
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()));
                if !entry.is_table() {
                    *entry = toml::Value::Table(toml::Table::new());
                }
                let toml::Value::Table(t) = entry else {
                    unreachable!("made a table above")
                };
                table = t;
            }
            table.insert(last.to_string(), default.clone());
        }
        out
    }

    /// Checks a section's parameters: every key declared, every value of
    /// its type, in its range, one of its choices. The first problem found,
    /// in the section's key order, is the error.
    pub fn check(&self, params: &toml::Table) -> Result<(), ParamError> {
        self.check_table("", params)
    }

    fn check_table(&self, prefix: &str, table: &toml::Table) -> Result<(), ParamError> {
        for (k, v) in table {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            if let Some(spec) = self.get(&key) {
                check_value(spec, &spec.ty, &key, v)?;
                continue;
            }
            let nested = format!("{key}.");
            if self.specs.iter().any(|s| s.key.starts_with(&nested)) {
                match v {
                    toml::Value::Table(t) => self.check_table(&key, t)?,
                    other => {
                        return Err(ParamError::new(key, "a table", describe_value(other)));
                    }
                }
                continue;
            }
            let here: Vec<String> = self
                .specs
                .iter()
                .filter_map(|s| {
                    let rest = if prefix.is_empty() {
                        Some(s.key.as_str())
                    } else {
                        s.key.strip_prefix(&format!("{prefix}."))
                    }?;
                    Some(rest.split('.').next().unwrap_or(rest).to_string())
                })
                .fold(Vec::new(), |mut keys, k| {
                    if !keys.contains(&k) {
                        keys.push(k);
                    }
                    keys
                });
            let expected = if here.is_empty() {
                "no parameters here".to_string()
            } else {
                format!("one of the keys {}", here.join(", "))
            };
            return Err(ParamError::new(key, expected, "an unknown key"));
        }
        Ok(())
    }
}

fn check_value(
    spec: &ParamSpec,
    ty: &ParamType,
    key: &str,
    value: &toml::Value,
) -> Result<(), ParamError> {
    let wrong = || ParamError::new(key, spec.expected_of(ty), describe_value(value));
    let number = |x: f64| {
        if x.is_finite() && (spec.min..=spec.max).contains(&x) {
            Ok(())
        } else {
            Err(ParamError::new(key, spec.expected_of(ty), x))
        }
    };
    match (ty, value) {
        (ParamType::Any, _) => Ok(()),
        (ParamType::Bool, toml::Value::Boolean(_)) => Ok(()),
        (ParamType::Str, toml::Value::String(_)) => Ok(()),
        (ParamType::Table, toml::Value::Table(_)) => Ok(()),
        (ParamType::Int, toml::Value::Integer(i)) => number(*i as f64),
        (ParamType::Float, toml::Value::Integer(i)) => number(*i as f64),
        (ParamType::Float, toml::Value::Float(x)) => number(*x),
        (ParamType::Choice(choices), toml::Value::String(s)) => {
            if choices.iter().any(|c| c == s) {
                Ok(())
            } else {
                Err(wrong())
            }
        }
        (ParamType::Numbers, toml::Value::Array(items)) => {
            for (i, item) in items.iter().enumerate() {
                let key = format!("{key}.{i}");
                match item {
                    toml::Value::Array(row) => {
                        for (j, x) in row.iter().enumerate() {
                            check_value(spec, &ParamType::Float, &format!("{key}.{j}"), x)?;
                        }
                    }
                    x => check_value(spec, &ParamType::Float, &key, x)?,
                }
            }
            Ok(())
        }
        (ParamType::Array(element), toml::Value::Array(items)) => {
            for (i, item) in items.iter().enumerate() {
                check_value(spec, element, &format!("{key}.{i}"), item)?;
            }
            Ok(())
        }
        _ => Err(wrong()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(text: &str) -> toml::Table {
        text.parse().unwrap()
    }

    fn schema() -> ParamSchema {
        ParamSchema::from_defaults(&table(
            "rate_hz = 100.0\nport = \"emulate\"\nretries = 3\nrows = [0.5, 1.0]\n[mount]\npitch_deg = 20.0\n[emulator]\nfaults = []\n",
        ))
        .range("rate_hz", 1.0, 100.0)
        .range("retries", 0.0, 20.0)
        .range("mount.pitch_deg", -90.0, 90.0)
        .typed("emulator.faults", ParamType::strings())
        .choices("emulator.faults", &["silent", "garbage"])
        .optional("render", ParamType::Bool, "render pixels")
    }

    #[test]
    fn types_and_defaults_come_from_the_defaults_and_nest_back() {
        let s = schema();
        assert_eq!(s.get("rate_hz").unwrap().ty, ParamType::Float);
        assert_eq!(s.get("retries").unwrap().ty, ParamType::Int);
        assert_eq!(s.get("rows").unwrap().ty, ParamType::floats());
        assert_eq!(s.get("mount.pitch_deg").unwrap().ty, ParamType::Float);
        let defaults = s.defaults();
        assert_eq!(defaults["mount"]["pitch_deg"].as_float(), Some(20.0));
        assert!(!defaults.contains_key("render"));
        s.check(&defaults).unwrap();
    }

    #[test]
    fn each_problem_names_key_expected_and_found() {
        let s = schema();
        let err = |text: &str| s.check(&table(text)).unwrap_err();
        assert_eq!(
            err("rate_hz = 250"),
            ParamError::new("rate_hz", "a number in [1, 100]", "250")
        );
        assert_eq!(
            err("rate_hz = \"fast\""),
            ParamError::new("rate_hz", "a number in [1, 100]", "a string (\"fast\")")
        );
        assert_eq!(
            err("retries = 2.5").to_string(),
            "retries: expected an integer in [0, 20], found 2.5"
        );
        assert_eq!(err("mount = 3").key, "mount");
        assert_eq!(
            err("[mount]\npitch_deg = 91").to_string(),
            "mount.pitch_deg: expected a number in [-90, 90], found 91"
        );
        assert_eq!(
            err("[mount]\nyaw = 1").to_string(),
            "mount.yaw: expected one of the keys pitch_deg, found an unknown key"
        );
        let unknown = err("speed = 1");
        assert_eq!(unknown.key, "speed");
        for key in [
            "rate_hz", "port", "retries", "rows", "mount", "emulator", "render",
        ] {
            assert!(unknown.expected.contains(key), "{unknown}");
        }
        assert_eq!(
            err("[emulator]\nfaults = [\"silent\", \"loud\"]").to_string(),
            "emulator.faults.1: expected one of \"silent\", \"garbage\", found a string (\"loud\")"
        );
        assert_eq!(err("rows = [1.0, \"x\"]").key, "rows.1");
        assert_eq!(err("render = 1").expected, "a boolean");
        assert_eq!(err("rate_hz = nan").found, "NaN");
    }

    #[test]
    fn types_read_as_written() {
        assert_eq!(ParamType::strings().describe(), "an array of strings");
        assert_eq!(
            ParamType::Array(Box::new(ParamType::floats())).describe(),
            "an array of arrays of numbers"
        );
        assert_eq!(
            ParamType::Array(Box::new(ParamType::choice(&["a", "b"]))).describe(),
            "an array of strings, each one of \"a\", \"b\""
        );
    }

    #[test]
    fn ranges_read_as_written() {
        let s = ParamSchema::from_defaults(&table("a = 0.5\nb = 1.0"))
            .range("a", 1.0 / 3.0, 1.0)
            .range("b", 0.0, f64::INFINITY);
        assert_eq!(s.get("a").unwrap().expected(), "a number in [0.333333, 1]");
        assert_eq!(s.get("b").unwrap().expected(), "a number >= 0");
        assert_eq!(number(0.1), "0.1");
        assert_eq!(number(-90.0), "-90");
        assert_eq!(number(4_000_000.0), "4000000");
    }

    #[test]
    fn an_integer_is_a_number_and_an_optional_key_is_accepted() {
        let s = schema();
        s.check(&table("rate_hz = 50\nrender = true\nrows = [1, 2]"))
            .unwrap();
    }
}
