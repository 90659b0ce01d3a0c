//! Whether a range of this process's memory may be read: a plugin's
//! descriptor is a tree of pointers the library promises, and one wild
//! pointer (a name at address 0x10) would kill the host with SIGSEGV.
//! Every pointer the descriptor gives is checked against the readable
//! mappings of `/proc/self/maps` before it is followed.

/// Whether `len` bytes from `addr` lie within readable mappings (adjacent
/// ones count as one). `len` 0 is always readable. Where `/proc/self/maps`
/// cannot be read (not Linux), every range is taken as readable, as before.
pub fn readable(addr: usize, len: usize) -> bool {
    if len == 0 {
        return true;
    }
    let Some(end) = addr.checked_add(len) else {
        return false;
    };
    let Ok(maps) = std::fs::read_to_string("/proc/self/maps") else {
        return true;
    };
    let mut ranges: Vec<(usize, usize)> = maps
        .lines()
        .filter_map(|line| {
            let mut fields = line.split_whitespace();
            let (start, stop) = fields.next()?.split_once('-')?;
            let perms = fields.next()?;
            perms.starts_with('r').then_some((
                usize::from_str_radix(start, 16).ok()?,
                usize::from_str_radix(stop, 16).ok()?,
            ))
        })
        .collect();
    ranges.sort_unstable();
    let mut at = addr;
    for (start, stop) in ranges {
        if start <= at && at < stop {
            at = stop;
            if at >= end {
                return true;
            }
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::readable;

    #[test]
    fn the_stack_and_the_heap_are_readable_a_wild_pointer_is_not() {
        let on_stack = [0u8; 64];
        assert!(readable(on_stack.as_ptr() as usize, on_stack.len()));
        let on_heap = vec![0u8; 1 << 20];
        assert!(readable(on_heap.as_ptr() as usize, on_heap.len()));
        assert!(!readable(0x10, 10));
        assert!(!readable(usize::MAX - 4, 10));
        assert!(readable(0x10, 0));
    }
}
