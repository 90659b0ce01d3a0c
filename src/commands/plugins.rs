//! `exohal plugins`: the built-in plugins, the world plugins' tables, the
//! fault kinds, and what a plugin library provides.

use anyhow::Result;
use clap::Subcommand;
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum PluginsCommand {
    /// Every built-in plugin (name, device kinds, version and parameters),
    /// the world plugins' profile tables, the faults, and the plugin search
    /// path.
    List,
    /// Loads a plugin library and prints what it provides (exit 0), or
    /// says why it is not a usable plugin (exit 1).
    Inspect {
        /// The library (`libexohal_example.so`).
        file: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

pub fn plugins(command: &PluginsCommand) -> Result<()> {
    if let PluginsCommand::Inspect { file, json } = command {
        let plugin = exohal_hal::plugin::dynamic::load(file)?;
        let text = if *json {
            serde_json::to_string_pretty(&exohal_hal::plugin::dynamic::manifest_json(&plugin))?
        } else {
            exohal_hal::plugin::dynamic::manifest_text(&plugin)
        };
        println!("{text}");
        return Ok(());
    }
    let registry = exohal::builtin::registry();
    for p in registry.plugins() {
        let info = p.info();
        let kinds: Vec<&str> = info.kinds.iter().map(|k| k.name()).collect();
        println!(
            "{} {} [{}]: {}",
            info.name,
            info.version,
            kinds.join(", "),
            info.summary
        );
        for kind in info.kinds {
            let schema = p.schema(*kind);
            if schema.specs().is_empty() {
                println!("  {kind}: (no parameters)");
                continue;
            }
            println!("  {kind}:");
            print_parameters(&schema);
        }
    }
    println!("worlds (a profile's table, checked as a device section is):");
    for world in registry.worlds() {
        for table in world.tables() {
            let opens = if table.opens_world {
                "runs in its world"
            } else {
                "read, no world of its own"
            };
            println!(
                "  [{}] (plugin {}; {opens}): {}",
                table.name,
                world.name(),
                table.doc
            );
            print_parameters(&table.schema);
        }
    }
    println!("faults (exohal run --fault DEVICE:KIND@T_S, or a profile's [[faults]]):");
    use exohal_hal::plugin::fault::FaultTarget;
    // The IMUs' and motors' faults are their plugins' emulators'; the
    // camera's, the classifier's and the recorder's are hal's own.
    for (kind, plugin, offer) in registry.fault_offers() {
        let devices: Vec<&str> = FaultTarget::ALL
            .iter()
            .filter(|t| t.device_kind() == Some(kind))
            .map(|t| t.path())
            .collect();
        println!("  {}:", devices.join(", "));
        println!(
            "    ({}: plugin {plugin} with {})",
            offer.devices, offer.when
        );
        for fault in offer.faults {
            println!("    {}: {}", fault.name, fault.does);
        }
    }
    for target in FaultTarget::ALL {
        if let Some(own) = target.kinds() {
            println!("  {}:", target.path());
            for fault in own {
                println!("    {}: {}", fault.name, fault.does);
            }
        }
    }
    let dirs: Vec<String> = registry
        .search_path()
        .iter()
        .map(|d| d.display().to_string())
        .collect();
    println!(
        "plugin libraries are looked for in: {} (EXOHAL_PLUGIN_PATH, then the executable's folder)",
        dirs.join(", ")
    );
    // Listed, not loaded: loading runs a library's code (`inspect` does).
    let prefix = format!("{}exohal_", std::env::consts::DLL_PREFIX);
    let suffix = std::env::consts::DLL_SUFFIX;
    for dir in registry.search_path() {
        let Ok(entries) = std::fs::read_dir(dir) else {
            continue;
        };
        let mut found: Vec<String> = entries
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(&prefix) && n.ends_with(suffix))
            .collect();
        found.sort();
        for name in found {
            println!(
                "  {} (exohal plugins inspect it to see what it provides)",
                dir.join(name).display()
            );
        }
    }
    Ok(())
}

/// One line a parameter: its default (or that it is optional), what it
/// takes, and what it is.
fn print_parameters(schema: &exohal_hal::ParamSchema) {
    for spec in schema.specs() {
        let default = match &spec.default {
            Some(toml::Value::Table(t)) if t.is_empty() => "{}".to_string(),
            Some(toml::Value::Table(t)) => format!("{{ {} }}", inline(t)),
            Some(v) => v.to_string(),
            None => "(optional)".to_string(),
        };
        let doc = if spec.doc.is_empty() {
            String::new()
        } else {
            format!(": {}", spec.doc)
        };
        println!("    {} = {default}  # {}{doc}", spec.key, spec.expected());
    }
}

/// A table's keys on one line, `a = 1, b = "x"`.
fn inline(table: &toml::Table) -> String {
    table
        .iter()
        .map(|(k, v)| format!("{k} = {v}"))
        .collect::<Vec<_>>()
        .join(", ")
}
