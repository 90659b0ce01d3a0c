//! What a plugin library says about itself, read and checked
//! ([`read_descriptor`]), and profile parameters checked against the
//! schema it declares ([`check_params`]).

use crate::plugin::DeviceKind;
use crate::plugin::params::{ParamError, ParamSchema, ParamSpec, ParamType};
use exohal_plugin::abi::{self, PluginDescriptor, StrRef};

/// Most parameters a plugin may declare.
pub const MAX_PARAMS: usize = 256;
/// Longest name or key, bytes.
pub const MAX_NAME_LEN: usize = 64;
/// Longest version, summary or doc line, bytes.
pub const MAX_TEXT_LEN: usize = 4096;
/// Most values of an array parameter.
pub const MAX_FLOATS: usize = 4096;
/// Why a descriptor was rejected.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct DescriptorError(pub String);

/// One parameter a plugin declares, as the host keeps it.
#[derive(Clone, Debug, PartialEq)]
pub struct DeclaredParam {
    /// The profile key.
    pub name: String,
    /// One line on it.
    pub doc: String,
    /// The kinds it applies to.
    pub kinds: Vec<DeviceKind>,
    /// Its default, which also gives its type.
    pub default: toml::Value,
    /// Least value, for numbers.
    pub min: f64,
    /// Greatest value, for numbers.
    pub max: f64,
}

impl DeclaredParam {
    /// "a boolean", "an integer", "a float" or "a string".
    pub fn type_name(&self) -> &'static str {
        type_name(&self.default)
    }
}

fn type_name(v: &toml::Value) -> &'static str {
    match v {
        toml::Value::Array(a) if a.iter().all(|x| x.is_float()) => "an array of numbers",
        toml::Value::Boolean(_) => "a boolean",
        toml::Value::Integer(_) => "an integer",
        toml::Value::Float(_) => "a float",
        toml::Value::String(_) => "a string",
        toml::Value::Array(_) => "an array",
        toml::Value::Table(_) => "a table",
        toml::Value::Datetime(_) => "a date",
    }
}

/// What a descriptor says, checked and copied out of the library.
#[derive(Clone, Debug, PartialEq)]
pub struct Manifest {
    /// The name profiles use.
    pub name: String,
    /// Its version.
    pub version: String,
    /// One line on what it is.
    pub summary: String,
    /// The kinds it provides, each with its function table.
    pub kinds: Vec<DeviceKind>,
    /// Whether its classifier reads pixels.
    pub reads_pixels: bool,
    /// Whether its devices are hardware (real time only).
    pub hardware: bool,
    /// Its parameters.
    pub params: Vec<DeclaredParam>,
}

fn kind_bit(kind: DeviceKind) -> u32 {
    match kind {
        DeviceKind::Camera => abi::kind::CAMERA,
        DeviceKind::Classifier => abi::kind::CLASSIFIER,
        DeviceKind::Imu => abi::kind::IMU,
        DeviceKind::Motor => abi::kind::MOTOR,
    }
}

fn kinds_of(bits: u32) -> Vec<DeviceKind> {
    DeviceKind::ALL
        .into_iter()
        .filter(|k| bits & kind_bit(*k) != 0)
        .collect()
}

/// Reads a string of the descriptor, at most `max` bytes, UTF-8.
///
/// # Safety
/// As [`StrRef::bytes`] for strings the library promises.
unsafe fn text(what: &str, s: StrRef, max: usize) -> Result<String, DescriptorError> {
    if s.len > max {
        return Err(DescriptorError(format!(
            "{what} is {} bytes long, at most {max} allowed",
            s.len
        )));
    }
    if !s.ptr.is_null() && !super::memory::readable(s.ptr as usize, s.len) {
        return Err(DescriptorError(format!(
            "{what} points at {:p}, {} bytes that are not the library's readable memory (a wild pointer)",
            s.ptr, s.len
        )));
    }
    // SAFETY: forwarded; the length is bounded above, and the bytes are
    // mapped readable.
    let bytes = unsafe { s.bytes() }.ok_or_else(|| {
        DescriptorError(format!("{what} is a null pointer with length {}", s.len))
    })?;
    std::str::from_utf8(bytes)
        .map(str::to_string)
        .map_err(|e| DescriptorError(format!("{what} is not UTF-8 ({e})")))
}

fn check_name(what: &str, name: &str, extra: &[char]) -> Result<(), DescriptorError> {
    let ok = !name.is_empty()
        && name.chars().all(|c| {
            c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || extra.contains(&c)
        });
    if ok {
        Ok(())
    } else {
        Err(DescriptorError(format!(
            "{what} {name:?} must be 1 to {MAX_NAME_LEN} characters of a-z, 0-9, _{}",
            extra.iter().map(|c| format!(", {c}")).collect::<String>()
        )))
    }
}

/// Reads and checks the descriptor at `ptr`: first its ABI version and
/// size (8 bytes), and only when both are this build's, the rest.
///
/// # Safety
/// `ptr` is null or points to at least 8 readable bytes, and to a whole
/// [`PluginDescriptor`] (with the strings, parameters and tables it points
/// to) when those 8 bytes say version [`abi::ABI_VERSION`] and size
/// [`abi::DESCRIPTOR_SIZE`]: what a library built with `exohal_plugin`
/// promises.
pub unsafe fn read_descriptor(ptr: *const PluginDescriptor) -> Result<Manifest, DescriptorError> {
    if ptr.is_null() {
        return Err(DescriptorError(
            "the entry point returned no descriptor (null): the plugin failed to describe itself"
                .into(),
        ));
    }
    if !super::memory::readable(ptr as usize, 8) {
        return Err(DescriptorError(format!(
            "the entry point returned {ptr:p}, which is not readable memory (a wild pointer)"
        )));
    }
    // SAFETY: the first two fields are u32s at offsets 0 and 4 of every
    // version; read unaligned so that no alignment is assumed either.
    let (version, size) = unsafe {
        let header = ptr as *const u32;
        (
            std::ptr::read_unaligned(header),
            std::ptr::read_unaligned(header.add(1)),
        )
    };
    if version != abi::ABI_VERSION {
        return Err(DescriptorError(format!(
            "plugin ABI version {version}, but this exohal speaks version {}: rebuild the plugin against exohal-plugin {}",
            abi::ABI_VERSION,
            env!("CARGO_PKG_VERSION")
        )));
    }
    if size != abi::DESCRIPTOR_SIZE {
        return Err(DescriptorError(format!(
            "descriptor is {size} bytes, but ABI version {version} has {} bytes: the library was built for another platform or a broken ABI",
            abi::DESCRIPTOR_SIZE
        )));
    }
    if !super::memory::readable(ptr as usize, size as usize) {
        return Err(DescriptorError(format!(
            "the descriptor at {ptr:p} runs past readable memory"
        )));
    }
    // SAFETY: version and size match, so the whole struct is there.
    let d = unsafe { &*ptr };
    // SAFETY (for every `text` and slice below): the descriptor's pointers
    // are the library's promise, and lengths are bounded before reading.
    let name = unsafe { text("plugin name", d.name, MAX_NAME_LEN) }?;
    check_name("plugin name", &name, &['-'])?;
    let version = unsafe { text("plugin version", d.version, MAX_TEXT_LEN) }?;
    let summary = unsafe { text("plugin summary", d.summary, MAX_TEXT_LEN) }?;
    if d.kinds == 0 || d.kinds & !abi::kind::ALL != 0 {
        return Err(DescriptorError(format!(
            "device kinds 0x{:x}: expected a non-empty set of camera (1), classifier (2), imu (4), motor (8)",
            d.kinds
        )));
    }
    if d.flags & !abi::flags::ALL != 0 {
        return Err(DescriptorError(format!(
            "unknown flags 0x{:x}",
            d.flags & !abi::flags::ALL
        )));
    }
    let tables = [
        (DeviceKind::Camera, d.camera.is_null()),
        (DeviceKind::Classifier, d.classifier.is_null()),
        (DeviceKind::Imu, d.imu.is_null()),
        (DeviceKind::Motor, d.motor.is_null()),
    ];
    for (kind, null) in tables {
        let declared = d.kinds & kind_bit(kind) != 0;
        if declared && null {
            return Err(DescriptorError(format!(
                "declares {kind} devices but has no {kind} function table"
            )));
        }
        if !declared && !null {
            return Err(DescriptorError(format!(
                "has a {kind} function table but does not declare {kind} devices"
            )));
        }
    }
    if d.param_count > MAX_PARAMS {
        return Err(DescriptorError(format!(
            "declares {} parameters, at most {MAX_PARAMS} allowed",
            d.param_count
        )));
    }
    let specs: &[abi::ParamSpec] = if d.param_count == 0 {
        &[]
    } else if d.params.is_null() {
        return Err(DescriptorError(format!(
            "declares {} parameters at a null pointer",
            d.param_count
        )));
    } else if !super::memory::readable(
        d.params as usize,
        d.param_count * std::mem::size_of::<abi::ParamSpec>(),
    ) {
        return Err(DescriptorError(format!(
            "declares {} parameters at {:p}, which is not readable memory (a wild pointer)",
            d.param_count, d.params
        )));
    } else {
        unsafe { std::slice::from_raw_parts(d.params, d.param_count) }
    };
    let mut params: Vec<DeclaredParam> = Vec::with_capacity(specs.len());
    for (i, spec) in specs.iter().enumerate() {
        let pname = unsafe { text(&format!("parameter {i}'s name"), spec.name, MAX_NAME_LEN) }?;
        check_name(&format!("parameter {i}'s name"), &pname, &[])?;
        if pname == "plugin" {
            return Err(DescriptorError(
                "parameter \"plugin\": the key is the host's (it names the plugin)".into(),
            ));
        }
        if params.iter().any(|p| p.name == pname) {
            return Err(DescriptorError(format!(
                "parameter {pname:?} is declared twice"
            )));
        }
        let what = format!("parameter {pname:?}");
        let doc = unsafe { text(&format!("{what}'s doc"), spec.doc, MAX_TEXT_LEN) }?;
        if spec.kinds == 0 || spec.kinds & !d.kinds != 0 {
            return Err(DescriptorError(format!(
                "{what} applies to kinds 0x{:x}, which are not a non-empty subset of the plugin's 0x{:x}",
                spec.kinds, d.kinds
            )));
        }
        if spec.min.is_nan() || spec.max.is_nan() || spec.min > spec.max {
            return Err(DescriptorError(format!(
                "{what} has the range [{}, {}]",
                spec.min, spec.max
            )));
        }
        let v = spec.default;
        let default = match v.ty {
            abi::param_type::BOOL if v.boolean <= 1 => toml::Value::Boolean(v.boolean == 1),
            abi::param_type::BOOL => {
                return Err(DescriptorError(format!(
                    "{what}: boolean default {} is neither 0 nor 1",
                    v.boolean
                )));
            }
            abi::param_type::INT => toml::Value::Integer(v.integer),
            abi::param_type::FLOAT if v.float.is_finite() => toml::Value::Float(v.float),
            abi::param_type::FLOAT => {
                return Err(DescriptorError(format!(
                    "{what}: float default {} is not finite",
                    v.float
                )));
            }
            abi::param_type::STRING => toml::Value::String(unsafe {
                text(&format!("{what}'s default"), v.string, MAX_TEXT_LEN)
            }?),
            abi::param_type::FLOATS => {
                if v.float_count > MAX_FLOATS {
                    return Err(DescriptorError(format!(
                        "{what}: default of {} floats, at most {MAX_FLOATS} allowed",
                        v.float_count
                    )));
                }
                let values: &[f64] = if v.float_count == 0 {
                    &[]
                } else if v.floats.is_null() {
                    return Err(DescriptorError(format!(
                        "{what}: default of {} floats at a null pointer",
                        v.float_count
                    )));
                } else {
                    unsafe { std::slice::from_raw_parts(v.floats, v.float_count) }
                };
                toml::Value::Array(values.iter().map(|&f| toml::Value::Float(f)).collect())
            }
            other => {
                return Err(DescriptorError(format!(
                    "{what} has unknown type {other} (1 bool, 2 int, 3 float, 4 string, 5 floats)"
                )));
            }
        };
        let schema = DeclaredParam {
            name: pname,
            doc,
            kinds: kinds_of(spec.kinds),
            default,
            min: spec.min,
            max: spec.max,
        };
        if let Err(e) = check_value(&schema, &schema.default) {
            return Err(DescriptorError(format!(
                "{what}: its default: expected {}, found {}",
                e.expected, e.found
            )));
        }
        params.push(schema);
    }
    Ok(Manifest {
        name,
        version,
        summary,
        kinds: kinds_of(d.kinds),
        reads_pixels: d.flags & abi::flags::READS_PIXELS != 0,
        hardware: d.flags & abi::flags::HARDWARE != 0,
        params,
    })
}

/// The numbers of an array parameter's value, rows flattened; `None` when
/// it is not an array of numbers (or of arrays of numbers).
pub(super) fn flat_numbers(value: &toml::Value) -> Option<Vec<f64>> {
    let mut out = Vec::new();
    for item in value.as_array()? {
        match item {
            toml::Value::Integer(i) => out.push(*i as f64),
            toml::Value::Float(f) => out.push(*f),
            toml::Value::Array(row) => {
                for x in row {
                    match x {
                        toml::Value::Integer(i) => out.push(*i as f64),
                        toml::Value::Float(f) => out.push(*f),
                        _ => return None,
                    }
                }
            }
            _ => return None,
        }
    }
    Some(out)
}

impl DeclaredParam {
    /// The parameter as the host's contract declares it
    /// ([`crate::plugin::params`]): a `floats` parameter takes an array of numbers
    /// or of rows of numbers.
    pub fn spec(&self) -> ParamSpec {
        let ty = match &self.default {
            toml::Value::Array(_) => ParamType::Numbers,
            toml::Value::Boolean(_) => ParamType::Bool,
            toml::Value::Integer(_) => ParamType::Int,
            toml::Value::Float(_) => ParamType::Float,
            _ => ParamType::Str,
        };
        let mut spec = ParamSpec::new(self.name.clone(), ty, Some(self.default.clone()));
        spec.min = self.min;
        spec.max = self.max;
        spec.doc = self.doc.clone();
        spec
    }
}

/// Checks one value against its declaration, and an array's length.
fn check_value(schema: &DeclaredParam, value: &toml::Value) -> Result<(), ParamError> {
    schema.spec().check(value)?;
    if let Some(numbers) = flat_numbers(value).filter(|n| n.len() > MAX_FLOATS) {
        return Err(ParamError::new(
            schema.name.clone(),
            format!("at most {MAX_FLOATS} numbers"),
            numbers.len(),
        ));
    }
    Ok(())
}

impl Manifest {
    /// The parameters of `kind`, as the host checks every plugin's.
    pub fn schema(&self, kind: DeviceKind) -> ParamSchema {
        self.params
            .iter()
            .filter(|p| p.kinds.contains(&kind))
            .fold(ParamSchema::new(), |schema, p| schema.with(p.spec()))
    }
}

/// Checks a profile section's parameters for `kind` against the schema and
/// returns every declared parameter of the kind, defaults filled in (an
/// integer given for a float arrives as a float).
pub fn check_params(
    manifest: &Manifest,
    kind: DeviceKind,
    params: &toml::Table,
) -> Result<Vec<(String, toml::Value)>, ParamError> {
    manifest.schema(kind).check(params)?;
    manifest
        .params
        .iter()
        .filter(|p| p.kinds.contains(&kind))
        .map(|schema| {
            let value = params.get(&schema.name).unwrap_or(&schema.default);
            let value = match (&schema.default, value) {
                (toml::Value::Float(_), toml::Value::Integer(i)) => toml::Value::Float(*i as f64),
                (_, v) => v.clone(),
            };
            check_value(schema, &value).map(|()| (schema.name.clone(), value))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use exohal_core::{Classifier, DeviceError};
    use exohal_plugin::{Context, Exported, Kind, ParamDecl, Params};

    struct Two;

    impl exohal_plugin::Plugin for Two {
        const NAME: &'static str = "two";
        const VERSION: &'static str = "1.2.3";
        const SUMMARY: &'static str = "a classifier and an imu";
        const KINDS: &'static [Kind] = &[Kind::Classifier, Kind::Imu];

        fn parameters() -> Vec<ParamDecl> {
            vec![
                ParamDecl::float("gain", 0.5, "a gain").range(0.0, 1.0),
                ParamDecl::int("count", 3, "a count")
                    .range(1.0, 10.0)
                    .for_kind(Kind::Classifier),
                ParamDecl::string("port", "/dev/ttyUSB0", "a port").for_kind(Kind::Imu),
                ParamDecl::bool("fast", false, "go fast").for_kind(Kind::Imu),
                ParamDecl::floats("rows", &[0.0, 1.0], "a matrix").for_kind(Kind::Imu),
            ]
        }

        fn classifier(
            _params: &Params,
            ctx: &Context,
        ) -> Result<Box<dyn Classifier + Send>, DeviceError> {
            Err(ctx.config_error("not made in these tests"))
        }
    }

    fn exported() -> &'static Exported {
        static E: std::sync::OnceLock<Exported> = std::sync::OnceLock::new();
        E.get_or_init(Exported::new::<Two>)
    }

    /// A copy of the good descriptor, changed by `edit`, read back.
    fn read_edited(edit: impl FnOnce(&mut PluginDescriptor)) -> Result<Manifest, DescriptorError> {
        // SAFETY: a bitwise copy of a valid descriptor; its pointers stay
        // valid (they point into the static Exported).
        let mut d: PluginDescriptor = unsafe { std::ptr::read(exported().descriptor()) };
        edit(&mut d);
        // SAFETY: `d` is a whole descriptor with valid pointers.
        unsafe { read_descriptor(&d) }
    }

    fn table(text: &str) -> toml::Table {
        text.parse().unwrap()
    }

    #[test]
    fn a_good_descriptor_reads_back_in_full() {
        let m = read_edited(|_| {}).unwrap();
        assert_eq!((m.name.as_str(), m.version.as_str()), ("two", "1.2.3"));
        assert_eq!(m.kinds, vec![DeviceKind::Classifier, DeviceKind::Imu]);
        assert!(m.reads_pixels && !m.hardware);
        let names: Vec<&str> = m.params.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["gain", "count", "port", "fast", "rows"]);
        assert_eq!(m.params[0].kinds, m.kinds, "no kind given: every kind");
        assert_eq!(m.params[1].kinds, vec![DeviceKind::Classifier]);
        assert_eq!(
            m.params[4].default,
            toml::Value::Array(vec![0.0.into(), 1.0.into()])
        );
    }

    #[test]
    fn the_header_is_checked_before_anything_else() {
        let e = read_edited(|d| {
            d.abi_version = 2;
            // Were the rest read, this would fault.
            d.name = StrRef {
                ptr: 8 as *const u8,
                len: 3,
            };
        })
        .unwrap_err();
        assert!(
            e.0.contains("plugin ABI version 2") && e.0.contains("speaks version 1"),
            "{e}"
        );
        let e = read_edited(|d| d.struct_size = 40).unwrap_err();
        assert!(e.0.contains("descriptor is 40 bytes"), "{e}");
        // SAFETY: null is allowed.
        let e = unsafe { read_descriptor(std::ptr::null()) }.unwrap_err();
        assert!(e.0.contains("null"), "{e}");
    }

    #[test]
    fn every_bad_field_is_named() {
        type Edit = Box<dyn FnOnce(&mut PluginDescriptor)>;
        let cases: Vec<(Edit, &str)> = vec![
            (
                Box::new(|d| d.name = StrRef::new("Two Words")),
                "plugin name \"Two Words\"",
            ),
            (Box::new(|d| d.name = StrRef::EMPTY), "plugin name \"\""),
            (
                Box::new(|d| {
                    d.name = StrRef {
                        ptr: b"\xff\xfe".as_ptr(),
                        len: 2,
                    }
                }),
                "plugin name is not UTF-8",
            ),
            (
                Box::new(|d| {
                    d.summary = StrRef {
                        ptr: std::ptr::null(),
                        len: 5,
                    }
                }),
                "plugin summary is a null pointer",
            ),
            (Box::new(|d| d.kinds = 0), "device kinds 0x0"),
            (Box::new(|d| d.kinds |= 16), "device kinds 0x16"),
            (Box::new(|d| d.flags = 8), "unknown flags 0x8"),
            (
                Box::new(|d| d.imu = std::ptr::null()),
                "declares imu devices but has no imu function table",
            ),
            (
                Box::new(|d| d.motor = d.imu as *const abi::MotorTable),
                "has a motor function table but does not declare motor devices",
            ),
            (Box::new(|d| d.param_count = MAX_PARAMS + 1), "at most 256"),
            (
                Box::new(|d| d.params = std::ptr::null()),
                "5 parameters at a null pointer",
            ),
        ];
        for (edit, expected) in cases {
            let e = read_edited(edit).unwrap_err();
            assert!(e.0.contains(expected), "{e} lacks {expected:?}");
        }
    }

    #[test]
    fn bad_parameter_declarations_are_named() {
        let spec = |edit: &dyn Fn(&mut abi::ParamSpec)| {
            // SAFETY: as in read_edited.
            let mut specs: Vec<abi::ParamSpec> = unsafe {
                let d = &*exported().descriptor();
                std::slice::from_raw_parts(d.params, d.param_count).to_vec()
            };
            edit(&mut specs[1]);
            let e = read_edited(|d| d.params = specs.as_ptr()).unwrap_err();
            drop(specs);
            e.0
        };
        assert!(spec(&|s| s.name = StrRef::new("gain")).contains("\"gain\" is declared twice"));
        assert!(spec(&|s| s.name = StrRef::new("plugin")).contains("the key is the host's"));
        assert!(spec(&|s| s.name = StrRef::new("Gain")).contains("must be 1 to 64"));
        assert!(spec(&|s| s.kinds = abi::kind::MOTOR).contains("not a non-empty subset"));
        assert!(spec(&|s| s.min = f64::NAN).contains("range [NaN"));
        assert!(spec(&|s| s.default.ty = 9).contains("unknown type 9"));
        assert!(
            spec(&|s| s.default.integer = 11)
                .contains("its default: expected an integer in [1, 10], found 11")
        );
        assert!(
            spec(&|s| {
                s.default.ty = abi::param_type::FLOAT;
                s.default.float = f64::INFINITY;
            })
            .contains("not finite")
        );
        assert!(
            spec(&|s| {
                s.default.ty = abi::param_type::BOOL;
                s.default.boolean = 2;
            })
            .contains("neither 0 nor 1")
        );
    }

    #[test]
    fn profile_parameters_are_checked_against_the_schema() {
        let m = read_edited(|_| {}).unwrap();
        let k = DeviceKind::Classifier;
        let all = check_params(&m, k, &table("gain = 1")).unwrap();
        assert_eq!(
            all,
            vec![
                ("gain".to_string(), toml::Value::Float(1.0)),
                ("count".to_string(), toml::Value::Integer(3)),
            ],
            "an integer for a float arrives as a float; defaults fill the rest"
        );
        let e = check_params(&m, k, &table("port = \"x\"")).unwrap_err();
        assert_eq!(
            e,
            ParamError::new("port", "one of the keys gain, count", "an unknown key"),
            "a parameter of another kind is unknown here"
        );
        let e = check_params(&m, k, &table("count = 0.5")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "count: expected an integer in [1, 10], found 0.5"
        );
        let e = check_params(&m, k, &table("gain = 2.0")).unwrap_err();
        assert_eq!(e.to_string(), "gain: expected a number in [0, 1], found 2");
        let e = check_params(&m, k, &table("gain = nan")).unwrap_err();
        assert_eq!((e.key.as_str(), e.found.as_str()), ("gain", "NaN"));
        let imu = DeviceKind::Imu;
        let ok = check_params(&m, imu, &table("rows = [[0.5, 1], [2, 3]]\nfast = true")).unwrap();
        assert_eq!(flat_numbers(&ok[3].1).unwrap(), vec![0.5, 1.0, 2.0, 3.0]);
        let e = check_params(&m, imu, &table("rows = [\"a\"]")).unwrap_err();
        assert_eq!(e.key, "rows.0");
        assert!(e.expected.starts_with("a number"), "{e}");
        let e = check_params(&m, imu, &table("fast = 1")).unwrap_err();
        assert_eq!(e.to_string(), "fast: expected a boolean, found 1");
    }
}
