//! Work spread over cores on a thread pool built for the call. Never rayon's global pool: a
//! process forked after that pool exists (Python's multiprocessing "fork", the default on
//! Linux) inherits the pool's bookkeeping but not its threads, and the first parallel call
//! in the child would wait forever.

use crate::error::{CoreError, CoreResult};

/// Runs `work` on a fresh pool of `threads` threads (None or 0: one per core).
pub fn on_local_pool<R: Send>(threads: Option<usize>, work: impl FnOnce() -> R + Send) -> CoreResult<R> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .map_err(|e| CoreError::Config(format!("threads: {e}")))?;
    Ok(pool.install(work))
}
