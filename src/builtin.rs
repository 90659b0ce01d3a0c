//! The built-in plugins: the one list of backends compiled into exohal.
//! A new built-in backend is one line here (docs/new-device.md).

use exohal_hal::Registry;

/// The profiles that ship with exohal, embedded: (name, TOML text), the
/// files of `profiles/`. `exohal run --profile NAME` finds them from any
/// directory.
pub const SHIPPED_PROFILES: &[(&str, &str)] = &[
    ("sim", include_str!("../profiles/sim.toml")),
    (
        "sim-vision-off",
        include_str!("../profiles/sim-vision-off.toml"),
    ),
    ("sim-exo-off", include_str!("../profiles/sim-exo-off.toml")),
    ("sim-candle", include_str!("../profiles/sim-candle.toml")),
    ("replay", include_str!("../profiles/replay.toml")),
    ("emulated", include_str!("../profiles/emulated.toml")),
    ("exosuit", include_str!("../profiles/exosuit.toml")),
    ("images", include_str!("../profiles/images.toml")),
];

/// Every built-in plugin, the makers of worlds (a simulated walk, a
/// recording played back) and the shipped profiles, with plugin libraries
/// looked for on [`plugin_search_path`].
pub fn registry() -> Registry {
    let mut r = Registry::new();
    r.register(Box::new(exohal_sim::SimPlugin));
    r.register(Box::new(exohal_stub::plugin::StubPlugin));
    r.register(Box::new(exohal_stub::plugin::ConstantPlugin));
    r.register(Box::new(exohal_replay::ReplayPlugin));
    r.register(Box::new(exohal_bno055::Bno055Plugin));
    r.register(Box::new(exohal_ak60::plugin::Ak60Plugin));
    r.register(Box::new(exohal_c920::plugin::C920Plugin));
    r.register(Box::new(exohal_c920::plugin::ImagesPlugin));
    r.register(Box::new(exohal_candle::plugin::CandlePlugin));
    r.register_world(Box::new(exohal_sim::SimWorldPlugin));
    r.register_world(Box::new(exohal_replay::ReplayWorldPlugin));
    for (name, text) in SHIPPED_PROFILES {
        r.register_profile(name, text);
    }
    r.set_search_path(plugin_search_path());
    r
}

/// Where plugins named in a profile but not built in are looked for: each
/// folder of `EXOHAL_PLUGIN_PATH` (separated by `:`), then the folder of the
/// exohal executable (where `cargo build` puts the workspace's plugin
/// libraries).
pub fn plugin_search_path() -> Vec<std::path::PathBuf> {
    let mut dirs: Vec<std::path::PathBuf> = std::env::var_os("EXOHAL_PLUGIN_PATH")
        .map(|v| {
            std::env::split_paths(&v)
                .filter(|p| !p.as_os_str().is_empty())
                .collect()
        })
        .unwrap_or_default();
    if let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(|d| d.to_path_buf()))
    {
        dirs.push(dir);
    }
    dirs
}
