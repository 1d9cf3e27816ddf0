//! The offline work pool: `n` independent jobs on a few scoped threads, each taking the next
//! index as it finishes one, results in index order. (The online path has no pool: one daemon
//! loop per process.)

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Runs `f(0..n)` on `threads` workers (at least one); the results in index order. A panic in
/// a job is passed on once the workers are done.
pub fn run_indexed<T: Send>(threads: usize, n: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let next = AtomicUsize::new(0);
    let slots: Vec<Mutex<Option<T>>> = (0..n).map(|_| Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..threads.max(1) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= n {
                        break;
                    }
                    let r = f(i);
                    *slots[i].lock().expect("a slot is written once") = Some(r);
                }
            });
        }
    });
    slots
        .into_iter()
        .map(|m| {
            m.into_inner()
                .expect("a slot is written once")
                .expect("every job ran")
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_job_runs_once_and_results_keep_their_order() {
        let runs = AtomicUsize::new(0);
        let out = run_indexed(3, 100, |i| {
            runs.fetch_add(1, Ordering::Relaxed);
            i * i
        });
        assert_eq!(runs.load(Ordering::Relaxed), 100);
        assert_eq!(out, (0..100).map(|i| i * i).collect::<Vec<_>>());
        assert!(run_indexed(2, 0, |i| i).is_empty());
    }
}
