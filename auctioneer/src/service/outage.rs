//! The auctioneer's own outage: while it has no router (a client whose
//! router died or whose link is down), nothing it waits for can reach it,
//! so no deadline runs against the patients. The patients' clock stands
//! still from the moment the router went; when it comes back, every
//! deadline the main task keeps (a round's, an absent patient's allowance
//! and grace period, a report wait) moves on by the time it was away.
//!
//! For at most the grace period: past it, the outage is the auctioneer's
//! own, its clock runs again (moved on by the grace period once) and the
//! patients away for longer than their grace period are out for good, as
//! when they go away one by one.

use std::time::{Duration, Instant};

/// Where the auctioneer's link to its router stands.
#[derive(Debug)]
pub(super) struct Outage {
    /// The longest stretch of an outage the clock stands still for.
    cap: Duration,
    /// Since when it has had no router, and whether the cap is used up.
    since: Option<(Instant, bool)>,
}

impl Outage {
    pub(super) fn new(cap: Duration) -> Outage {
        Outage { cap, since: None }
    }

    /// The router went at `now`.
    pub(super) fn lost(&mut self, now: Instant) {
        self.since.get_or_insert((now, false));
    }

    /// The router is back at `now`: how far the deadlines move on.
    pub(super) fn back(&mut self, now: Instant) -> Duration {
        match self.since.take() {
            Some((since, false)) => now.saturating_duration_since(since).min(self.cap),
            Some((_, true)) | None => Duration::ZERO,
        }
    }

    /// Called at [`wake`](Self::wake): an outage that reached its cap
    /// moves the deadlines on by the cap, once, and the clock runs again.
    pub(super) fn tick(&mut self, now: Instant) -> Duration {
        match &mut self.since {
            Some((since, used)) if !*used && now.saturating_duration_since(*since) >= self.cap => {
                *used = true;
                self.cap
            }
            _ => Duration::ZERO,
        }
    }

    /// Whether the patients' clock stands still.
    pub(super) fn holds(&self) -> bool {
        matches!(self.since, Some((_, false)))
    }

    /// When [`tick`](Self::tick) must be called, while the clock stands
    /// still.
    pub(super) fn wake(&self) -> Option<Instant> {
        match self.since {
            Some((since, false)) => Some(since + self.cap),
            _ => None,
        }
    }

    /// The patients' clock: `now`, or while it stands still, the instant
    /// the router went.
    pub(super) fn clock(&self, now: Instant) -> Instant {
        match self.since {
            Some((since, false)) => since,
            _ => now,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: Duration = Duration::from_secs(1);

    #[test]
    fn a_short_outage_stops_the_clock_for_as_long_as_it_lasts() {
        let t0 = Instant::now();
        let mut o = Outage::new(10 * S);
        assert!(!o.holds());
        assert_eq!(o.clock(t0 + S), t0 + S);
        o.lost(t0);
        // A second loss while down changes nothing.
        o.lost(t0 + S);
        assert!(o.holds());
        assert_eq!(o.clock(t0 + 3 * S), t0);
        assert_eq!(o.wake(), Some(t0 + 10 * S));
        assert_eq!(o.tick(t0 + 3 * S), Duration::ZERO);
        assert_eq!(o.back(t0 + 3 * S), 3 * S);
        assert!(!o.holds() && o.wake().is_none());
        assert_eq!(o.back(t0 + 4 * S), Duration::ZERO);
    }

    #[test]
    fn a_long_outage_moves_the_deadlines_on_by_the_cap_once() {
        let t0 = Instant::now();
        let mut o = Outage::new(2 * S);
        o.lost(t0);
        assert_eq!(o.tick(t0 + 2 * S), 2 * S);
        assert!(!o.holds() && o.wake().is_none());
        assert_eq!(o.clock(t0 + 5 * S), t0 + 5 * S);
        assert_eq!(o.tick(t0 + 6 * S), Duration::ZERO);
        // Back after the cap: the deadlines already moved on.
        assert_eq!(o.back(t0 + 7 * S), Duration::ZERO);
        // The next outage has its own cap.
        o.lost(t0 + 8 * S);
        assert!(o.holds());
        assert_eq!(o.back(t0 + 9 * S), S);
    }
}
