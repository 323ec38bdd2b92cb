//! The allocator the `ocp` binary and the benchmarks install: the system's, with large
//! blocks advised to transparent huge pages (Linux, where they are enabled for `madvise`).
//! A mesh of 10⁵ nodes allocates some 100 MB of factors and per-node values, written once
//! or a few times each; at 4 KiB a page, the kernel's page faults on those first writes
//! cost as much as the elimination itself (40,000 faults, a third of the solve). With
//! huge pages it is a fault per 2 MiB. The library works with any allocator.

use std::alloc::{GlobalAlloc, Layout, System};

/// Bytes from which a block is advised: below it there is no aligned 2 MiB to back.
const HUGE_MIN_BYTES: usize = 2 << 20;

/// [`System`], with blocks of at least 2 MiB advised to huge pages.
pub struct LargePages;

// SAFETY: every block comes from `System` and goes back to it unchanged; the advice only
// tells the kernel how to back pages of a live block.
unsafe impl GlobalAlloc for LargePages {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller's contract for `layout`, passed on.
        let p = unsafe { System.alloc(layout) };
        advise(p, layout.size());
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: as `alloc`.
        let p = unsafe { System.alloc_zeroed(layout) };
        advise(p, layout.size());
        p
    }

    unsafe fn dealloc(&self, p: *mut u8, layout: Layout) {
        // SAFETY: `p` came from `System` with this layout.
        unsafe { System.dealloc(p, layout) }
    }

    unsafe fn realloc(&self, p: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: `p` came from `System` with this layout; the caller's contract for
        // `new_size`, passed on.
        let q = unsafe { System.realloc(p, layout, new_size) };
        advise(q, new_size);
        q
    }
}

#[cfg(target_os = "linux")]
fn advise(p: *mut u8, bytes: usize) {
    const PAGE: usize = 4096;
    if p.is_null() || bytes < HUGE_MIN_BYTES {
        return;
    }
    let start = (p as usize).next_multiple_of(PAGE);
    let end = (p as usize + bytes) / PAGE * PAGE;
    // SAFETY: the range lies within the block just allocated, and MADV_HUGEPAGE changes
    // neither its contents nor its validity. A refusal (huge pages disabled) is harmless.
    unsafe {
        libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
    }
}

#[cfg(not(target_os = "linux"))]
fn advise(_: *mut u8, _: usize) {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_large_and_small_keep_their_contents() {
        for size in [8, 4 << 20, 9 << 20] {
            let layout = Layout::from_size_align(size, 8).unwrap();
            // SAFETY: a non-zero layout; each block is written within its size and freed once.
            unsafe {
                let p = LargePages.alloc_zeroed(layout);
                assert!(!p.is_null());
                assert!((0..size).step_by(4096).all(|i| *p.add(i) == 0));
                p.write_bytes(7, size);
                let q = LargePages.realloc(p, layout, 2 * size);
                assert!((0..size).step_by(4096).all(|i| *q.add(i) == 7));
                LargePages.dealloc(q, Layout::from_size_align(2 * size, 8).unwrap());
            }
        }
    }
}
