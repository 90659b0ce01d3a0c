//! `exohal profiles`: the profiles, or one resolved.

use super::{profiles_dir, warn_about};
use anyhow::Result;
use clap::Subcommand;

#[derive(Subcommand)]
pub enum ProfilesCommand {
    /// The shipped profiles and those in ./profiles.
    List,
    /// A profile as it resolves, after overrides, with every default.
    Show {
        /// Profile name or path.
        name: String,
        /// Overrides a key (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
}

pub fn profiles(command: &ProfilesCommand) -> Result<()> {
    let registry = exohal::builtin::registry();
    let dir = profiles_dir();
    match command {
        ProfilesCommand::List => {
            for (name, origin) in registry.available_profiles(dir.as_deref()) {
                let description = registry
                    .load_profile(&origin_spec(&name, &origin), &[], dir.as_deref())
                    .map(|p| p.description.unwrap_or_default())
                    .unwrap_or_else(|e| format!("invalid: {e}"));
                println!("{name:<16} {origin:<28} {description}");
            }
        }
        ProfilesCommand::Show { name, set } => {
            let profile = registry.load_profile(name, set, dir.as_deref())?;
            warn_about(&profile);
            println!("# {}", profile.origin);
            print!("{}", toml::to_string_pretty(&profile.resolved)?);
        }
    }
    Ok(())
}

pub fn origin_spec(name: &str, origin: &str) -> String {
    if origin.starts_with("builtin:") {
        name.to_string()
    } else {
        origin.to_string()
    }
}
