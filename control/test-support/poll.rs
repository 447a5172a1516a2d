//! Waiting for a condition in the process tests: poll with a deadline, never a bare sleep as
//! synchronisation. Included with `#[path = "../../test-support/poll.rs"] mod poll;`.

use std::time::{Duration, Instant};

/// Poll `what` until it returns `Some`, or panic naming `what_for` at the deadline.
pub fn poll<T>(limit: Duration, what_for: &str, mut what: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = what() {
            return v;
        }
        assert!(
            start.elapsed() < limit,
            "timed out after {limit:?} waiting for {what_for}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}
