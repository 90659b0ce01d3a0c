//! A plugin library checked as a file before `dlopen` maps it: the dynamic
//! loader maps every loadable segment the ELF headers name, and touching a
//! page past the end of a truncated file raises SIGBUS, which kills the
//! host without a word. Checked here with the `object` crate: an ELF
//! shared object for this machine, every segment within the file, and the
//! entry point exported as a defined function (a name exported as data
//! would be called as code: SIGSEGV).

use object::read::{Object, ObjectSegment, ObjectSymbol};
use object::{Architecture, BinaryFormat, ObjectKind, SymbolKind};
use std::io::Read;
use std::path::Path;

/// The largest library read for the check, bytes.
pub const MAX_LIBRARY_BYTES: u64 = 1 << 30;

/// What is wrong with a plugin library's file, found before `dlopen`.
#[derive(Debug, thiserror::Error)]
pub enum LibraryDefect {
    /// Its metadata could not be read.
    #[error("cannot open: {0}")]
    Open(std::io::Error),
    /// A device, a FIFO or another file that is not a regular one.
    #[error("not a regular file (a device, a FIFO or a socket), so no library")]
    NotAFile,
    /// Larger than any plugin library.
    #[error("{0} bytes: larger than any plugin library ({MAX_LIBRARY_BYTES} bytes at most)")]
    TooLarge(u64),
    /// Its bytes could not be read.
    #[error("cannot read: {0}")]
    Read(std::io::Error),
    /// Its program headers run past its end.
    #[error("truncated: its program headers run past the file's end ({length} bytes): {source}")]
    HeadersTruncated {
        /// The file's length, bytes.
        length: u64,
        /// What `object` said.
        source: object::Error,
    },
    /// A loadable segment runs past its end.
    #[error(
        "truncated: a segment's {size} bytes at offset {offset} run past the file's end ({length} bytes)"
    )]
    SegmentTruncated {
        /// The segment's size in the file, bytes.
        size: u64,
        /// Its offset in the file, bytes.
        offset: u64,
        /// The file's length, bytes.
        length: u64,
    },
    /// Not an object file `object` reads.
    #[error(
        "not a loadable shared library: not ELF ({source}), {length} bytes starting {start:02x?}"
    )]
    NotElf {
        /// What `object` said.
        source: object::Error,
        /// The file's length, bytes.
        length: usize,
        /// Its first bytes (at most 4).
        start: Vec<u8>,
    },
    /// An object file of another format.
    #[error("a {0:?} file, not an ELF shared library")]
    OtherFormat(BinaryFormat),
    /// An ELF file that is not a shared library.
    #[error("an ELF {0:?} file, not a shared library (build the plugin as a cdylib)")]
    NotShared(ObjectKind),
    /// Built for another machine.
    #[error("built for {built:?}, but this machine is {host:?}")]
    OtherArchitecture {
        /// The library's architecture.
        built: Architecture,
        /// This machine's.
        host: Architecture,
    },
    /// The entry point is not exported.
    #[error(
        "exports no `{0}`: not an exohal plugin (plugins export it with exohal_plugin::export_plugin!)"
    )]
    NoEntryPoint(String),
    /// The entry point is imported, not defined.
    #[error("`{0}` is imported, not defined, by the library")]
    EntryPointImported(String),
    /// The entry point is exported as data, not code.
    #[error("`{entry}` is exported as {kind:?}, not as a function: calling it would run data")]
    EntryPointNotCode {
        /// The entry point's name.
        entry: String,
        /// What it is exported as.
        kind: SymbolKind,
    },
}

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
fn check_segments(data: &[u8]) -> Result<(), LibraryDefect> {
    use object::read::elf::{FileHeader, ProgramHeader};
    let length = data.len() as u64;
    let Ok(header) = object::elf::FileHeader64::<object::Endianness>::parse(data) else {
        // Not a 64-bit ELF file: the full parse below says what it is.
        return Ok(());
    };
    let Ok(endian) = header.endian() else {
        return Ok(());
    };
    let headers = header
        .program_headers(endian, data)
        .map_err(|source| LibraryDefect::HeadersTruncated { length, source })?;
    for segment in headers {
        if segment.p_type(endian) != object::elf::PT_LOAD {
            continue;
        }
        let (offset, size) = (segment.p_offset(endian), segment.p_filesz(endian));
        if offset.checked_add(size).is_none_or(|end| end > length) {
            return Err(LibraryDefect::SegmentTruncated {
                size,
                offset,
                length,
            });
        }
    }
    Ok(())
}

/// Checks the library at `path` exporting `entry`; `Err` says what is
/// wrong with the file, for the load error.
pub fn check_library(path: &Path, entry: &str) -> Result<(), LibraryDefect> {
    let metadata = std::fs::metadata(path).map_err(LibraryDefect::Open)?;
    // Not opened unless a regular file: a FIFO would block the open, and a
    // device (/dev/zero) reports no length and never ends.
    if !metadata.is_file() {
        return Err(LibraryDefect::NotAFile);
    }
    let length = metadata.len();
    if length > MAX_LIBRARY_BYTES {
        return Err(LibraryDefect::TooLarge(length));
    }
    // At most the length checked, should the file grow meanwhile.
    let mut data = Vec::new();
    std::fs::File::open(path)
        .and_then(|file| file.take(length).read_to_end(&mut data))
        .map_err(LibraryDefect::Read)?;
    check_segments(&data)?;
    let file = object::File::parse(&*data).map_err(|source| LibraryDefect::NotElf {
        source,
        length: data.len(),
        start: data[..data.len().min(4)].to_vec(),
    })?;
    if file.format() != BinaryFormat::Elf {
        return Err(LibraryDefect::OtherFormat(file.format()));
    }
    if file.kind() != ObjectKind::Dynamic {
        return Err(LibraryDefect::NotShared(file.kind()));
    }
    if let Some(host) = host_architecture()
        && file.architecture() != host
    {
        return Err(LibraryDefect::OtherArchitecture {
            built: file.architecture(),
            host,
        });
    }
    for segment in file.segments() {
        let (offset, size) = segment.file_range();
        if offset.checked_add(size).is_none_or(|end| end > length) {
            return Err(LibraryDefect::SegmentTruncated {
                size,
                offset,
                length,
            });
        }
    }
    let symbol = file
        .dynamic_symbols()
        .find(|s| s.name() == Ok(entry))
        .ok_or_else(|| LibraryDefect::NoEntryPoint(entry.into()))?;
    if symbol.is_undefined() {
        return Err(LibraryDefect::EntryPointImported(entry.into()));
    }
    if symbol.kind() != SymbolKind::Text {
        return Err(LibraryDefect::EntryPointNotCode {
            entry: entry.into(),
            kind: symbol.kind(),
        });
    }
    Ok(())
}
