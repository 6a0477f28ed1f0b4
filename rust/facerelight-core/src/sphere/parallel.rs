//! Small deterministic helpers over `std::thread::scope`: every item is computed by the
//! same code whatever the number of threads, so results do not depend on the machine.

use std::sync::atomic::{AtomicUsize, Ordering};

/// More threads than this gain nothing on maps of a few tens of thousands of cells.
const MAX_WORKERS: usize = 8;

/// Threads to use for `items` items when each thread should get at least
/// `min_items_per_worker` of them.
pub(crate) fn worker_count(items: usize, min_items_per_worker: usize) -> usize {
    let wanted = items / min_items_per_worker.max(1);
    if wanted < 2 {
        // Small jobs skip the query, which can read cgroup files on Linux.
        return 1;
    }
    let available = std::thread::available_parallelism().map_or(1, |n| n.get());
    available.min(MAX_WORKERS).min(wanted).max(1)
}

/// `job(state, i)` for every `i` in `0..n`, in index order. Threads take indices one at a
/// time from a shared counter, which balances items of uneven cost; each thread owns a
/// scratch `state` made by `init`.
pub(crate) fn map_indexed<S, T, I, F>(n: usize, workers: usize, init: I, job: F) -> Vec<T>
where
    I: Fn() -> S + Sync,
    F: Fn(&mut S, usize) -> T + Sync,
    T: Send,
{
    if workers <= 1 || n <= 1 {
        let mut state = init();
        return (0..n).map(|i| job(&mut state, i)).collect();
    }
    let next = AtomicUsize::new(0);
    let mut pairs: Vec<(usize, T)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                scope.spawn(|| {
                    let mut state = init();
                    let mut done = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= n {
                            break done;
                        }
                        done.push((i, job(&mut state, i)));
                    }
                })
            })
            .collect();
        let mut all = Vec::with_capacity(n);
        for handle in handles {
            match handle.join() {
                Ok(done) => all.extend(done),
                // A worker can only panic on a bug; hand the panic on unchanged.
                Err(payload) => std::panic::resume_unwind(payload),
            }
        }
        all
    });
    pairs.sort_unstable_by_key(|&(i, _)| i);
    pairs.into_iter().map(|(_, t)| t).collect()
}

/// `f(input_chunk, output_chunk)` over matching chunks of `input` and `output` (same
/// length), split evenly over `workers` threads.
pub(crate) fn for_each_chunk<A, B, F>(input: &[A], output: &mut [B], workers: usize, f: F)
where
    A: Sync,
    B: Send,
    F: Fn(&[A], &mut [B]) + Sync,
{
    if workers <= 1 || input.len() <= 1 {
        f(input, output);
        return;
    }
    let chunk = input.len().div_ceil(workers);
    std::thread::scope(|scope| {
        for (a, b) in input.chunks(chunk).zip(output.chunks_mut(chunk)) {
            let f = &f;
            scope.spawn(move || f(a, b));
        }
    });
}
