//! Work shared between the calling thread and rayon's pool.
//!
//! `par_iter` from a thread outside the pool queues the work and blocks the
//! caller until pool threads pick it up; waking a sleeping thread takes
//! hundreds of microseconds on a virtual machine, as long as a whole small
//! batch of work. Here the caller works from the first microsecond and the
//! pool's threads join as they wake, taking items one at a time. Work too
//! short to pay for a wake-up stays on the caller: the pool is only asked
//! when the caller says it is worth it, because the caller must then wait
//! for every thread it asked, even one that wakes after all is done.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Run `f(i)` for every `i` in `0..n`, on the calling thread and, with
/// `share`, the pool's (for work of a few hundred microseconds or more).
///
/// Returns when every call has returned. A panic in `f` is re-raised here.
pub fn for_each_index(n: usize, share: bool, f: impl Fn(usize) + Sync) {
    let next = AtomicUsize::new(0);
    let work = || loop {
        let i = next.fetch_add(1, Ordering::Relaxed);
        if i >= n {
            break;
        }
        f(i);
    };
    if n <= 1 || !share {
        return work();
    }
    rayon::in_place_scope(|scope| {
        for _ in 1..rayon::current_num_threads().min(n) {
            scope.spawn(|_| work());
        }
        work();
    });
}

/// Run `f(item)` for every item, on the calling thread and, with `share`,
/// the pool's (see [`for_each_index`]); items move to whichever thread
/// takes them, so they may hold disjoint `&mut` parts of one output.
pub fn for_each_item<T: Send>(items: Vec<T>, share: bool, f: impl Fn(T) + Sync) {
    let slots: Vec<Mutex<Option<T>>> = items.into_iter().map(|t| Mutex::new(Some(t))).collect();
    for_each_index(slots.len(), share, |i| {
        // Each index is handed out once, so the slot is always full here.
        if let Some(item) = slots[i].lock().ok().and_then(|mut slot| slot.take()) {
            f(item);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_index_once() {
        for n in [0, 1, 2, 3, 100, 1001] {
            for share in [false, true] {
                let seen = Mutex::new(vec![0u32; n]);
                for_each_index(n, share, |i| seen.lock().unwrap()[i] += 1);
                let seen = seen.into_inner().unwrap();
                assert!(seen.iter().all(|&c| c == 1), "n = {n}, share = {share}");
            }
        }
    }

    #[test]
    fn items_write_their_own_parts() {
        let mut out = vec![0usize; 1000];
        let items: Vec<_> = out.chunks_mut(7).enumerate().collect();
        for_each_item(items, true, |(i, part)| part.fill(i));
        assert!(out.iter().enumerate().all(|(j, &v)| v == j / 7));
    }

    #[test]
    fn a_panic_reaches_the_caller() {
        let r = std::panic::catch_unwind(|| for_each_index(50, true, |i| assert!(i != 37)));
        assert!(r.is_err());
    }
}
