//! Buffers a frame's sums need only while they are summed, kept for the next frame: the
//! largest temporaries of a frame pair (the moments of a width, the σ^c sources of a chunk
//! of contacts and its slots) would otherwise be allocated, cleared and given back every
//! frame. Kept, they took a profile run of six widths from 1.22 to 1.08 s and its peak
//! memory from 94 to 80 MB (12 paper-size frame pairs, this 2-core machine).

use std::ops::{Deref, DerefMut};
use std::sync::Mutex;

/// Buffers of one type a pool keeps at most: it holds no more than were in use at once
/// (a frame's chunks of contacts, a width's moments per thread), this bounds it.
const KEPT: usize = 32;

/// A pool of buffers of `T`, shared by the threads (a buffer is often filled by one and
/// dropped by another).
pub type Pool<T> = Mutex<Vec<Vec<T>>>;

/// A vector of `len` copies of `value`, in a buffer of `pool` when it holds one, given
/// back to it when dropped.
pub struct Scratch<T: 'static> {
    vec: Vec<T>,
    pool: &'static Pool<T>,
}

impl<T: Clone + 'static> Scratch<T> {
    /// `len` copies of `value`.
    pub fn filled(pool: &'static Pool<T>, len: usize, value: T) -> Scratch<T> {
        let mut scratch = Scratch::empty(pool);
        scratch.vec.resize(len, value);
        scratch
    }
}

impl<T: 'static> Scratch<T> {
    /// An empty vector.
    pub fn empty(pool: &'static Pool<T>) -> Scratch<T> {
        let mut vec = lock(pool).pop().unwrap_or_default();
        vec.clear();
        Scratch { vec, pool }
    }
}

impl<T: 'static> Drop for Scratch<T> {
    fn drop(&mut self) {
        let vec = std::mem::take(&mut self.vec);
        let mut kept = lock(self.pool);
        if kept.len() < KEPT {
            kept.push(vec);
        }
    }
}

impl<T> Deref for Scratch<T> {
    type Target = Vec<T>;

    fn deref(&self) -> &Vec<T> {
        &self.vec
    }
}

impl<T> DerefMut for Scratch<T> {
    fn deref_mut(&mut self) -> &mut Vec<T> {
        &mut self.vec
    }
}

/// The pool's buffers, also after a thread panicked holding them (a buffer's contents do
/// not matter).
fn lock<T>(pool: &Pool<T>) -> std::sync::MutexGuard<'_, Vec<Vec<T>>> {
    pool.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Declares `$name`, a pool of buffers of `$t`.
macro_rules! pool {
    ($(#[$doc:meta])* $name:ident: $t:ty) => {
        $(#[$doc])*
        static $name: $crate::scratch::Pool<$t> = std::sync::Mutex::new(Vec::new());
    };
}
pub(crate) use pool;

impl<'a, T> IntoIterator for &'a Scratch<T> {
    type Item = &'a T;
    type IntoIter = std::slice::Iter<'a, T>;

    fn into_iter(self) -> Self::IntoIter {
        self.vec.iter()
    }
}
