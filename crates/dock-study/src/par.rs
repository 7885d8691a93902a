//! Work spread over the machine's cores with std threads (the study's cells are independent).

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Most worker threads: the project's machine has 2 cores; more than 16 would only contend.
pub const MAX_THREADS: usize = 16;

/// The number of worker threads: `available_parallelism`, capped by [`MAX_THREADS`].
pub fn threads() -> usize {
    std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .clamp(1, MAX_THREADS)
}

/// Runs `f(i)` for `i in 0..n` on `threads` threads and returns the results in index order.
/// `f` must be deterministic per index for the results not to depend on the thread count.
pub fn map<T: Send, F: Fn(usize) -> T + Sync>(n: usize, threads: usize, f: F) -> Vec<T> {
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<T>>> = Mutex::new((0..n).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..threads.clamp(1, MAX_THREADS) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= n {
                        break;
                    }
                    let r = f(i);
                    // A poisoned lock means another worker panicked; its panic is re-raised
                    // by the scope, so keeping going here loses nothing.
                    let mut g = out.lock().unwrap_or_else(|e| e.into_inner());
                    g[i] = Some(r);
                }
            });
        }
    });
    out.into_inner()
        .unwrap_or_else(|e| e.into_inner())
        .into_iter()
        .map(|r| r.expect("every index below n was taken by a worker"))
        .collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn results_come_back_in_index_order() {
        let v = super::map(100, 3, |i| i * i);
        assert_eq!(v, (0..100).map(|i| i * i).collect::<Vec<_>>());
        assert!(super::map(0, 2, |i| i).is_empty());
    }
}
