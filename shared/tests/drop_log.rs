//! The drop log is rate limited to one line per reason per second. Its own test binary: it
//! counts events through a scoped `tracing` subscriber, and tracing caches each call site's
//! interest process-wide, so another test logging drops on a parallel thread (as the frame
//! tests in `udp_frames.rs` do) could make this one miss events.

use trocar_shared::drops::{DropCounters, DropReason, LOG_INTERVAL_NS};

#[test]
fn drop_log_is_rate_limited_to_once_per_reason_per_second() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Arc;
    use tracing_subscriber::layer::{Context, Layer, SubscriberExt};

    struct CountEvents(Arc<AtomicUsize>);
    impl<S: tracing::Subscriber> Layer<S> for CountEvents {
        fn on_event(&self, _: &tracing::Event<'_>, _: Context<'_, S>) {
            self.0.fetch_add(1, Ordering::Relaxed);
        }
    }
    let lines = Arc::new(AtomicUsize::new(0));
    let subscriber = tracing_subscriber::registry().with(CountEvents(lines.clone()));
    tracing::subscriber::with_default(subscriber, || {
        let mut drops = DropCounters::new("test");
        // 1 kHz of garbage for 2.5 s, two reasons interleaved.
        for ms in 0..2_500u64 {
            drops.record(DropReason::BadMagic, None, ms * 1_000_000);
            drops.record(DropReason::BadTag, None, ms * 1_000_000);
        }
        assert_eq!(drops.count(DropReason::BadMagic), 2_500);
        assert_eq!(drops.last_logged_ns(DropReason::BadMagic), Some(2 * LOG_INTERVAL_NS));
    });
    // t = 0, 1 s, 2 s for each of two reasons.
    assert_eq!(lines.load(Ordering::Relaxed), 6);
}
