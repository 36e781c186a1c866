//! A zeroed buffer of lattice values whose first element lies on a 64-byte cache line, so that
//! each 64-byte chunk run of `stream_collide` is one whole line, which it can also write with
//! non-temporal stores when asked (see its `Stores`). A `Vec` guarantees only the alignment of its
//! element type.
//!
//! Buffers of [`HUGE_PAGE_MIN_BYTES`] or more start on a 2 MiB boundary and, on Linux, ask the
//! kernel for transparent huge pages before any page is touched (most systems grant them only on
//! request, `madvise` mode). A stream-collide step walks 38 streams through the two lattices, and
//! with 4 KiB pages each stream needs a new translation every 4 KiB; with 2 MiB pages the whole
//! lattice of a 192^3 grid fits the TLB. Measured on the 2-core reference machine, alternating in
//! one process (best of 10 steps, 192^3): BGK 116 -> 124 MLUPS in f32 and 62 -> 66 in f64, Ladd
//! 112 -> 119 and 48 -> 51. The advice changes no value; where the kernel refuses it, the buffer
//! is an ordinary one.

use std::alloc::{Layout, alloc, alloc_zeroed, dealloc, handle_alloc_error};
use std::ops::{Deref, DerefMut};
use std::ptr::NonNull;

/// The alignment of the buffer's start, one cache line.
pub const LINE_BYTES: usize = 64;

/// The size of a transparent huge page on x86-64 and the alignment of buffers that ask for them.
pub const HUGE_PAGE_BYTES: usize = 2 << 20;

/// Buffers of at least this many bytes are backed by huge pages where the system grants them:
/// smaller ones would waste up to a page on alignment and live in the caches anyway.
pub const HUGE_PAGE_MIN_BYTES: usize = 32 << 20;

/// Owns `len` values of `T`, all zero bits at creation, starting on a cache line.
pub struct AlignedBuf<T: Copy> {
    ptr: NonNull<T>,
    len: usize,
}

// SAFETY: the buffer owns its values like a `Vec` does; sharing or sending it is as safe as
// sharing or sending a `[T]` or a `Vec<T>`.
unsafe impl<T: Copy + Send> Send for AlignedBuf<T> {}
unsafe impl<T: Copy + Sync> Sync for AlignedBuf<T> {}

impl<T: Copy> AlignedBuf<T> {
    /// `len` values of all-zero bits (0.0 for the float types the lattice holds).
    ///
    /// Panics, like `vec!`, when `len` values of `T` do not fit an allocation; aborts through
    /// `handle_alloc_error` when the system has no memory for them (the scene's memory estimate
    /// refuses such grids before this is reached).
    pub fn zeroed(len: usize) -> Self {
        let layout = Self::layout(len);
        if layout.size() == 0 {
            // A dangling but aligned pointer, as `Vec` uses for an empty buffer.
            let ptr = NonNull::new(LINE_BYTES as *mut T).expect("the line size is not zero");
            return Self { ptr, len };
        }
        let raw = if layout.align() == HUGE_PAGE_BYTES {
            // SAFETY: the layout has a non-zero size.
            let raw = unsafe { alloc(layout) };
            if !raw.is_null() {
                advise_huge_pages(raw, layout.size());
                // SAFETY: `raw` holds `layout.size()` writable bytes; zeroing them is what
                // `alloc_zeroed` does, done after the advice so that the first touch of each
                // page faults in a huge one.
                unsafe { std::ptr::write_bytes(raw, 0, layout.size()) };
            }
            raw
        } else {
            // SAFETY: the layout has a non-zero size.
            unsafe { alloc_zeroed(layout) }
        } as *mut T;
        let Some(ptr) = NonNull::new(raw) else {
            handle_alloc_error(layout)
        };
        Self { ptr, len }
    }

    fn layout(len: usize) -> Layout {
        let bytes = len
            .checked_mul(std::mem::size_of::<T>())
            .expect("a lattice buffer's size in bytes overflows usize");
        let align = if bytes >= HUGE_PAGE_MIN_BYTES {
            HUGE_PAGE_BYTES
        } else {
            LINE_BYTES.max(std::mem::align_of::<T>())
        };
        Layout::from_size_align(bytes, align)
            .expect("a lattice buffer's size in bytes exceeds isize::MAX")
    }
}

/// Asks Linux to back `bytes` bytes at `ptr` (2 MiB aligned, untouched) with transparent huge
/// pages. It is advice: a kernel without them, or with them off, leaves ordinary pages, which
/// hold the same values.
fn advise_huge_pages(ptr: *mut u8, bytes: usize) {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: madvise reads no memory; the range is one allocation of ours.
        let rc = unsafe { libc::madvise(ptr as *mut libc::c_void, bytes, libc::MADV_HUGEPAGE) };
        if rc != 0 {
            log::debug!(
                "huge pages not granted for a {bytes}-byte lattice buffer: {}",
                std::io::Error::last_os_error()
            );
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (ptr, bytes);
}

impl<T: Copy> Drop for AlignedBuf<T> {
    fn drop(&mut self) {
        let layout = Self::layout(self.len);
        if layout.size() != 0 {
            // SAFETY: allocated in `zeroed` with this very layout.
            unsafe { dealloc(self.ptr.as_ptr() as *mut u8, layout) };
        }
    }
}

impl<T: Copy> Deref for AlignedBuf<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        // SAFETY: `ptr` holds `len` initialised values (zeroed at creation) owned by `self`.
        unsafe { std::slice::from_raw_parts(self.ptr.as_ptr(), self.len) }
    }
}

impl<T: Copy> DerefMut for AlignedBuf<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        // SAFETY: as in `deref`, and `&mut self` makes the borrow unique.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.as_ptr(), self.len) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_start_on_a_line_and_hold_zeros() {
        for len in [0usize, 1, 17, 19 * 4096 + 3] {
            let mut b = AlignedBuf::<f32>::zeroed(len);
            assert_eq!(b.len(), len);
            assert_eq!(b.as_ptr() as usize % LINE_BYTES, 0, "length {len}");
            assert!(b.iter().all(|v| *v == 0.0));
            if len > 0 {
                b[len - 1] = 2.5;
                assert_eq!(b[len - 1], 2.5);
            }
        }
        let d = AlignedBuf::<f64>::zeroed(1000);
        assert_eq!(d.as_ptr() as usize % LINE_BYTES, 0);
    }

    /// A buffer past the huge-page threshold starts on a huge page, holds zeros to its last
    /// value (it is zeroed by hand, not by the allocator), and frees with the layout it was made
    /// with; one just below keeps the line alignment.
    #[test]
    fn large_buffers_start_on_a_huge_page_and_hold_zeros() {
        let len = HUGE_PAGE_MIN_BYTES / 4 + 3;
        let mut b = AlignedBuf::<f32>::zeroed(len);
        assert_eq!(b.as_ptr() as usize % HUGE_PAGE_BYTES, 0);
        assert!(b.iter().all(|v| *v == 0.0));
        b[len - 1] = 1.5;
        assert_eq!(b[len - 1], 1.5);
        drop(b);
        let small = AlignedBuf::<f64>::zeroed(HUGE_PAGE_MIN_BYTES / 8 - 1);
        assert_eq!(small.as_ptr() as usize % LINE_BYTES, 0);
        assert!(small.iter().all(|v| *v == 0.0));
    }
}
