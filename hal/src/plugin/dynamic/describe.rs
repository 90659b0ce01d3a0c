//! What a plugin library provides, as text or JSON (`exohal plugins
//! inspect`): its manifest, read and checked by the loader.

use super::DynamicPlugin;
use crate::plugin::DeviceKind;
use exohal_plugin::abi::ABI_VERSION;
use serde_json::{Value, json};

fn kinds(k: &[DeviceKind]) -> Vec<&'static str> {
    k.iter().map(|k| k.name()).collect()
}

fn range(min: f64, max: f64) -> Option<String> {
    (min.is_finite() || max.is_finite()).then(|| format!("[{min}, {max}]"))
}

/// The manifest of `plugin` as the text `inspect` prints.
pub fn manifest_text(plugin: &DynamicPlugin) -> String {
    let m = plugin.manifest();
    let mut out = format!(
        "{}: exohal plugin {} {} (ABI version {ABI_VERSION})\n  {}\n  provides: {}\n",
        plugin.path().display(),
        m.name,
        m.version,
        m.summary,
        kinds(&m.kinds).join(", "),
    );
    let mut flags = Vec::new();
    if m.reads_pixels && m.kinds.contains(&DeviceKind::Classifier) {
        flags.push("its classifier reads pixels");
    }
    if m.hardware {
        flags.push("hardware: real-time runs only");
    }
    if !flags.is_empty() {
        out += &format!("  {}\n", flags.join("; "));
    }
    if m.params.is_empty() {
        out += "  parameters: none\n";
    } else {
        out += "  parameters:\n";
        for p in &m.params {
            out += &format!(
                "    {} ({}, {}) = {}{}: {}\n",
                p.name,
                kinds(&p.kinds).join(", "),
                p.type_name(),
                p.default,
                range(p.min, p.max)
                    .filter(|_| !p.default.is_str() && !p.default.is_bool())
                    .map(|r| format!(" in {r}"))
                    .unwrap_or_default(),
                p.doc
            );
        }
    }
    out.trim_end().to_string()
}

/// The manifest of `plugin` as JSON.
pub fn manifest_json(plugin: &DynamicPlugin) -> Value {
    let m = plugin.manifest();
    let params: Vec<Value> = m
        .params
        .iter()
        .map(|p| {
            json!({
                "name": p.name,
                "kinds": kinds(&p.kinds),
                "type": p.type_name().trim_start_matches("a ").trim_start_matches("an "),
                "default": serde_json::to_value(&p.default).unwrap_or(Value::Null),
                "min": p.min.is_finite().then_some(p.min),
                "max": p.max.is_finite().then_some(p.max),
                "doc": p.doc,
            })
        })
        .collect();
    json!({
        "path": plugin.path().display().to_string(),
        "abi_version": ABI_VERSION,
        "name": m.name,
        "version": m.version,
        "summary": m.summary,
        "kinds": kinds(&m.kinds),
        "reads_pixels": m.reads_pixels,
        "hardware": m.hardware,
        "parameters": params,
    })
}
