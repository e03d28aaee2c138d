//! Ctrl-C (SIGINT) and SIGTERM: the first asks the run to stop at the next stage boundary,
//! after the stage being computed has written its artifact, so the run directory stays
//! resumable and its recording readable; a second one ends the program at once.
//!
//! The flag is process-wide (a signal is). Library users who never call [`install`] get
//! today's behaviour; [`request`] sets the flag by hand (tests, embedding programs).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, LazyLock};

static REQUESTED: LazyLock<Arc<AtomicBool>> = LazyLock::new(|| Arc::new(AtomicBool::new(false)));

/// The exit status of a program stopped by Ctrl-C (128 + SIGINT), as shells report it.
pub const EXIT_CODE: i32 = 130;

/// The error a run returns when it stopped because it was asked to.
#[derive(Debug, thiserror::Error)]
#[error("interrupted before stage {stage} {shard}")]
pub struct Interrupted {
    /// The stage that was about to start.
    pub stage: String,
    /// Its shard.
    pub shard: String,
}

/// Install the handlers for SIGINT and SIGTERM: the first sets the flag ([`requested`]) and
/// `announce` is printed to stderr; a second one exits with [`EXIT_CODE`] at once.
pub fn install(announce: &'static str) -> std::io::Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    for sig in [SIGINT, SIGTERM] {
        // Registered first, so it sees the flag as the earlier signal left it.
        signal_hook::flag::register_conditional_shutdown(sig, EXIT_CODE, Arc::clone(&REQUESTED))?;
        signal_hook::flag::register(sig, Arc::clone(&REQUESTED))?;
    }
    // A signal handler cannot print safely: a thread says it once the flag is set.
    std::thread::Builder::new().name("interrupt".into()).spawn(move || {
        while !requested() {
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        eprintln!("\n{announce}");
    })?;
    Ok(())
}

/// Ask the run to stop at the next stage boundary.
pub fn request() {
    REQUESTED.store(true, Ordering::SeqCst);
}

/// Whether a stop was asked for.
pub fn requested() -> bool {
    REQUESTED.load(Ordering::SeqCst)
}

/// `Err(Interrupted)` when a stop was asked for: called before a stage starts.
pub fn check(stage: &str, shard: &str) -> anyhow::Result<()> {
    if requested() {
        return Err(Interrupted { stage: stage.into(), shard: shard.into() }.into());
    }
    Ok(())
}

/// Whether `e` (or what it wraps) is an [`Interrupted`].
pub fn is_interrupted(e: &anyhow::Error) -> bool {
    e.chain().any(|c| c.is::<Interrupted>())
}
