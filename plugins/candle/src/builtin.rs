//! Models compiled into the binary, named `builtin:NAME` wherever a weights
//! file is named (`classifier.weights = "builtin:sim-terrain"`), so that the
//! shipped profiles run from any directory and from an installed binary.
//!
//! Each is the safetensors file and its metadata TOML from `models/`,
//! byte for byte: `builtin:sim-terrain` loads exactly what
//! `models/sim-terrain-resnet18.safetensors` does.

/// A model inside the binary.
#[derive(Debug, PartialEq)]
pub struct BuiltinModel {
    /// Its name, after `builtin:`.
    pub name: &'static str,
    /// What it is, for listings and errors.
    pub summary: &'static str,
    /// The file it was built from, relative to the repository's root.
    pub file: &'static str,
    /// The weights: a safetensors file.
    pub safetensors: &'static [u8],
    /// The metadata file beside it (classes, input size, width,
    /// normalisation).
    pub metadata: &'static str,
}

/// The prefix that names a built-in model.
pub const PREFIX: &str = "builtin:";

/// Every built-in model.
pub static MODELS: &[BuiltinModel] = &[BuiltinModel {
    name: "sim-terrain",
    summary: "ResNet-18 of width 16, 96x96 input, trained on the sim camera's pictures (docs/training.md)",
    file: "models/sim-terrain-resnet18.safetensors",
    safetensors: include_bytes!("../../../models/sim-terrain-resnet18.safetensors"),
    metadata: include_str!("../../../models/sim-terrain-resnet18.toml"),
}];

/// The built-in model `name` (without the prefix).
pub fn find(name: &str) -> Option<&'static BuiltinModel> {
    MODELS.iter().find(|m| m.name == name)
}

/// The names of the built-in models, `builtin:` prefixed, comma-separated.
pub fn names() -> String {
    MODELS
        .iter()
        .map(|m| format!("{PREFIX}{}", m.name))
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_model_is_a_safetensors_file_with_parseable_metadata() {
        for model in MODELS {
            let header = u64::from_le_bytes(model.safetensors[..8].try_into().unwrap());
            assert!(
                8 + header as usize <= model.safetensors.len(),
                "{}",
                model.name
            );
            let meta: crate::model::MetaKeys = toml::from_str(model.metadata).unwrap();
            assert!(meta.classes.is_some(), "{}", model.name);
            assert_eq!(find(model.name), Some(model));
        }
        assert_eq!(find("no-such-model"), None);
        assert!(names().contains("builtin:sim-terrain"));
    }
}
