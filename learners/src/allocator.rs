//! The process-wide allocator and its tuning.
//!
//! burn allocates a fresh tensor per operation, and glibc returns large blocks to the OS, so
//! each reuse page-faults (with TLB shootdowns on VMs); mimalloc keeps them: training ran
//! 1.5-2x faster with it. Its default still decommits memory that stayed free for about a
//! second (mimalloc 3's `purge_delay`), and a training step's large buffers land on other
//! pages from step to step, so LingUNet training took ~13,000 page faults in 4 s (13% of the
//! main thread clearing fresh pages). [`keep_freed_memory`] makes it wait 10 s instead:
//! ~380 faults, ~10% more LingUNet maps per second; memory still goes back once a job idles.
#![allow(unsafe_code)]

use std::os::raw::{c_int, c_long};
use std::sync::Once;

/// The allocator of every program that links the learners.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// mimalloc 3's `mi_option_purge_delay` (the 16th entry of `mi_option_e` in the C header
/// `libmimalloc-sys` 0.1.49 builds; `allocator_keeps_freed_memory` reads it back).
const MI_OPTION_PURGE_DELAY: c_int = 15;

/// Milliseconds freed memory stays committed before mimalloc returns it to the OS.
pub const PURGE_DELAY_MS: c_long = 10_000;

unsafe extern "C" {
    fn mi_option_set(option: c_int, value: c_long);
    fn mi_option_get(option: c_int) -> c_long;
}

/// Runs [`keep_freed_memory`] when the program is loaded, before `main`: set later (say at
/// the first convolution), it did not reach the memory a PVN2 Stage 1 step reuses (still
/// ~13,000 faults in 4 s), set first it did (~500).
#[cfg(target_os = "linux")]
#[used]
#[unsafe(link_section = ".init_array")]
static KEEP_FREED_MEMORY_AT_LOAD: extern "C" fn() = {
    extern "C" fn at_load() {
        keep_freed_memory();
    }
    at_load
};

/// Sets mimalloc's purge delay to [`PURGE_DELAY_MS`] once per process (cheap to call again).
pub fn keep_freed_memory() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // SAFETY: mimalloc's option setters take a plain integer option id and value and may
        // be called at any time from any thread; the id is the header's purge delay.
        unsafe { mi_option_set(MI_OPTION_PURGE_DELAY, PURGE_DELAY_MS) }
    });
}

/// mimalloc's current purge delay, milliseconds.
pub fn purge_delay_ms() -> c_long {
    // SAFETY: as above; reading an option has no preconditions.
    unsafe { mi_option_get(MI_OPTION_PURGE_DELAY) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn allocator_keeps_freed_memory() {
        // mimalloc 3's default purge delay is 1000 ms (show_stats lists 'purge_delay': 1000):
        // reading that default back at index 15 pins the option id to this mimalloc.
        let before = purge_delay_ms();
        assert!(
            before == 1000 || before == PURGE_DELAY_MS,
            "option 15 is not mimalloc's purge delay here (read {before})"
        );
        keep_freed_memory();
        assert_eq!(purge_delay_ms(), PURGE_DELAY_MS);
    }
}
