//! A plugin library checked as a file before `dlopen` maps it: the dynamic
//! loader maps every loadable segment the ELF headers name, and touching a
//! page past the end of a truncated file raises SIGBUS, which kills the
//! host without a word. Checked here with the `object` crate: an ELF
//! shared object for this machine, every segment within the file, and the
//! entry point exported as a defined function (a name exported as data
//! would be called as code: SIGSEGV).

use object::read::{Object, ObjectSegment, ObjectSymbol};
use object::{Architecture, BinaryFormat, ObjectKind, SymbolKind};
use std::path::Path;

/// The largest library read for the check, bytes.
pub const MAX_LIBRARY_BYTES: u64 = 1 << 30;

/// The host's architecture, as `object` names it.
fn host_architecture() -> Option<Architecture> {
    match std::env::consts::ARCH {
        "x86_64" => Some(Architecture::X86_64),
        "aarch64" => Some(Architecture::Aarch64),
        "arm" => Some(Architecture::Arm),
        "riscv64" => Some(Architecture::Riscv64),
        "x86" => Some(Architecture::I386),
        _ => None,
    }
}

/// The program headers first, from the ELF header alone: what the loader
/// maps must lie within the file (a copy cut short keeps its headers and
/// loses the rest, section headers included).
fn check_segments(data: &[u8]) -> Result<(), String> {
    use object::read::elf::{FileHeader, ProgramHeader};
    let length = data.len() as u64;
    let Ok(header) = object::elf::FileHeader64::<object::Endianness>::parse(data) else {
        // Not a 64-bit ELF file: the full parse below says what it is.
        return Ok(());
    };
    let Ok(endian) = header.endian() else {
        return Ok(());
    };
    let headers = header.program_headers(endian, data).map_err(|e| {
        format!("truncated: its program headers run past the file's end ({length} bytes): {e}")
    })?;
    for segment in headers {
        if segment.p_type(endian) != object::elf::PT_LOAD {
            continue;
        }
        let (offset, size) = (segment.p_offset(endian), segment.p_filesz(endian));
        if offset.checked_add(size).is_none_or(|end| end > length) {
            return Err(format!(
                "truncated: a segment's {size} bytes at offset {offset} run past the file's end ({length} bytes)"
            ));
        }
    }
    Ok(())
}

/// Checks the library at `path` exporting `entry`; `Err` says what is
/// wrong with the file, for the load error.
pub fn check_library(path: &Path, entry: &str) -> Result<(), String> {
    let length = std::fs::metadata(path)
        .map_err(|e| format!("cannot open: {e}"))?
        .len();
    if length > MAX_LIBRARY_BYTES {
        return Err(format!(
            "{length} bytes: larger than any plugin library ({MAX_LIBRARY_BYTES} bytes at most)"
        ));
    }
    let data = std::fs::read(path).map_err(|e| format!("cannot read: {e}"))?;
    check_segments(&data)?;
    let file = object::File::parse(&*data).map_err(|e| {
        format!(
            "not a loadable shared library: not ELF ({e}), {} bytes starting {:02x?}",
            data.len(),
            &data[..data.len().min(4)]
        )
    })?;
    if file.format() != BinaryFormat::Elf {
        return Err(format!(
            "a {:?} file, not an ELF shared library",
            file.format()
        ));
    }
    if file.kind() != ObjectKind::Dynamic {
        return Err(format!(
            "an ELF {:?} file, not a shared library (build the plugin as a cdylib)",
            file.kind()
        ));
    }
    if let Some(host) = host_architecture() {
        if file.architecture() != host {
            return Err(format!(
                "built for {:?}, but this machine is {host:?}",
                file.architecture()
            ));
        }
    }
    for segment in file.segments() {
        let (offset, size) = segment.file_range();
        if offset.checked_add(size).is_none_or(|end| end > length) {
            return Err(format!(
                "truncated: a segment's {size} bytes at offset {offset} run past the file's end ({length} bytes)"
            ));
        }
    }
    let symbol = file
        .dynamic_symbols()
        .find(|s| s.name() == Ok(entry))
        .ok_or_else(|| {
            format!(
                "exports no `{entry}`: not an exohal plugin (plugins export it with exohal_plugin::export_plugin!)"
            )
        })?;
    if symbol.is_undefined() {
        return Err(format!(
            "`{entry}` is imported, not defined, by the library"
        ));
    }
    if symbol.kind() != SymbolKind::Text {
        return Err(format!(
            "`{entry}` is exported as {:?}, not as a function: calling it would run data",
            symbol.kind()
        ));
    }
    Ok(())
}
