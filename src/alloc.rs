//! The allocator the `ocp` binary and the benchmarks install: the system's, with large
//! blocks advised to transparent huge pages (Linux, where they are enabled for `madvise`).
//! A mesh of 10⁵ nodes allocates some 100 MB of factors and per-node values, written once
//! or a few times each; at 4 KiB a page, the kernel's page faults on those first writes
//! cost as much as the elimination itself (40,000 faults, a third of the solve). With
//! huge pages it is a fault per 2 MiB. Small blocks come from the heap, whose first
//! 28 MiB [`huge_heap`] backs with huge pages too. The library works with any allocator.

use std::alloc::{GlobalAlloc, Layout, System};

/// A transparent huge page (x86-64, aarch64 with 4 KiB base pages).
const HUGE_PAGE: usize = 2 << 20;

/// Bytes from which a block is advised: below it there is no aligned huge page to back.
const HUGE_MIN_BYTES: usize = HUGE_PAGE;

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

/// Bytes of the heap that [`huge_heap`] reserves: the largest block glibc lets come from
/// the heap rather than its own mapping (32 MiB) less the alignment.
pub const HUGE_HEAP_BYTES: usize = 28 << 20;

/// Backs the first [`HUGE_HEAP_BYTES`] of small blocks with huge pages: call it once, first
/// thing in `main`. Each of the many small vectors a solve allocates is written in a fresh
/// page, and a first write costs a page fault (some 3 µs in a VM): on a 49-interval direct
/// solve, 370 of its 570 faults and a third of its time. The heap is grown by one large
/// block aligned to 2 MiB, advised `MADV_HUGEPAGE` and freed again, so that later blocks
/// are carved from huge pages. Every thread allocates from this heap (one malloc arena;
/// another thread's arena would be a separate mapping). glibc on Linux only; elsewhere it
/// does nothing.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
pub fn huge_heap() {
    const HUGE: usize = HUGE_PAGE;
    let bytes = HUGE_HEAP_BYTES;
    // SAFETY: mallopt only changes glibc's malloc parameters; the block is freed once and
    // the pad is never freed (it is what keeps the heap's next block aligned). madvise
    // changes neither contents nor validity of the free range it is given, and a refusal
    // (huge pages disabled) is harmless.
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 1);
        // Keep the reserved range when it is free again, and grow by a huge page at least.
        libc::mallopt(libc::M_TRIM_THRESHOLD, (2 * bytes) as i32);
        libc::mallopt(libc::M_TOP_PAD, HUGE as i32);
        // The block must come from the heap, not a mapping of its own.
        libc::mallopt(libc::M_MMAP_THRESHOLD, (bytes + 2 * HUGE) as i32);
        let p = libc::malloc(bytes + HUGE) as usize;
        if p != 0 {
            // Freed into the top of the heap: the pad is carved from its start, up to the
            // next 2 MiB, and what follows it is advised.
            libc::free(p as *mut libc::c_void);
            let start = p.next_multiple_of(HUGE);
            if start - p > 64 {
                libc::malloc(start - p - 32);
            }
            let end = (p + bytes + HUGE) / HUGE * HUGE;
            if end > start {
                libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
            }
        }
        // glibc's initial threshold: large blocks get mappings of their own, as before.
        libc::mallopt(libc::M_MMAP_THRESHOLD, 128 << 10);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
pub fn huge_heap() {}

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
    fn the_huge_heap_serves_blocks_of_every_size() {
        huge_heap();
        let blocks: Vec<Vec<u64>> = (0..2000).map(|k| vec![k as u64; 1 + k % 700]).collect();
        assert!(
            blocks
                .iter()
                .enumerate()
                .all(|(k, b)| b.len() == 1 + k % 700 && b.iter().all(|&v| v == k as u64))
        );
        let big = vec![3u8; 40 << 20];
        assert!(big.iter().step_by(4096).all(|&v| v == 3));
    }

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
