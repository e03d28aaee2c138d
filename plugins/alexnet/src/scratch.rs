//! Recycled f32 buffers for the convolutions' tiles: their padded planes, im2col columns,
//! outputs and gradients (`crate::tiled`).
//!
//! A training step asks for the same buffers every time. A fresh allocation is zeroed by the
//! allocator or page-faulted and cleared by the kernel on every step, which `perf` put at a
//! sixth of a step when the columns were built for the whole batch (about 80 MB a
//! step for `alexnet_small`); these buffers are written over in full before they are read, so a
//! recycled one serves as it is. Our own rather than a pool crate's: a lock around a short list,
//! with buffers handed back on drop and a cap on what is kept, is all this needs.

use std::ops::{Deref, DerefMut};
use std::sync::{Mutex, PoisonError};

/// Spare buffers, at most `cap` bytes of them.
#[derive(Debug)]
struct Spares {
    bufs: Vec<Vec<f32>>,
    cap: usize,
}

impl Spares {
    /// The smallest spare that holds `len` values, set to that length (a shorter one is
    /// lengthened with zeros within its capacity, a longer one cut).
    fn take(&mut self, len: usize) -> Option<Vec<f32>> {
        let fit = self.bufs.iter().enumerate().filter(|(_, v)| v.capacity() >= len).min_by_key(|(_, v)| v.capacity());
        let (i, _) = fit?;
        let mut v = self.bufs.swap_remove(i);
        v.resize(len, 0.0);
        Some(v)
    }

    /// Keep `v` if it fits under the cap.
    fn give(&mut self, v: Vec<f32>) {
        let kept: usize = self.bufs.iter().map(|v| v.capacity() * size_of::<f32>()).sum();
        if v.capacity() > 0 && kept + v.capacity() * size_of::<f32>() <= self.cap {
            self.bufs.push(v);
        }
    }
}

/// The process's spares: at most 512 MiB. Since the convolutions run in tiles of about 1 MB of
/// columns a group, a step's buffers are a few MB; the cap bounds what a long-lived process
/// keeps, and a buffer it has no room for is freed.
static SPARE: Mutex<Spares> = Mutex::new(Spares { bufs: Vec::new(), cap: 512 << 20 });

/// A buffer of f32 values taken from the spares (or allocated), handed back when dropped.
#[derive(Debug, Default)]
pub(crate) struct Scratch(Vec<f32>);

impl Scratch {
    /// `len` values with whatever a recycled buffer held: the caller writes each before it
    /// reads it.
    pub(crate) fn dirty(len: usize) -> Self {
        let taken = SPARE.lock().unwrap_or_else(PoisonError::into_inner).take(len);
        Self(taken.unwrap_or_else(|| vec![0.0; len]))
    }

    /// `len` zeros.
    pub(crate) fn zeroed(len: usize) -> Self {
        let mut s = Self::dirty(len);
        s.0.fill(0.0);
        s
    }
}

impl Deref for Scratch {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        &self.0
    }
}

impl DerefMut for Scratch {
    fn deref_mut(&mut self) -> &mut [f32] {
        &mut self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let v = std::mem::take(&mut self.0);
        SPARE.lock().unwrap_or_else(PoisonError::into_inner).give(v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The smallest spare that fits is given out, cut or lengthened to the size asked for and
    /// with its old values; nothing fits a larger request; the cap holds.
    #[test]
    fn spares_give_out_the_smallest_fit_and_keep_under_their_cap() {
        let mut s = Spares { bufs: Vec::new(), cap: 4 * 3000 };
        s.give(vec![1.0; 1000]);
        s.give(vec![2.0; 1500]);
        s.give(vec![3.0; 2000]);
        // 1000 + 1500 values fit under the cap of 3000; the third would not.
        assert_eq!(s.bufs.len(), 2);
        let a = s.take(800).unwrap();
        assert_eq!((a.len(), a[0]), (800, 1.0));
        assert!(s.take(1600).is_none());
        let b = s.take(1200).unwrap();
        assert_eq!((b.len(), b[1199]), (1200, 2.0));
        assert!(s.take(1).is_none());
        // Back and out again at a longer length than it had: the new values are zeros.
        s.give(a);
        let a = s.take(1000).unwrap();
        assert_eq!((a[799], a[800], a[999]), (1.0, 0.0, 0.0));
        assert_eq!(Scratch::zeroed(900).iter().filter(|&&v| v != 0.0).count(), 0);
    }
}
