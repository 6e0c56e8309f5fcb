//! Reconnect policy: exponential backoff with a cap (DESIGN.md §7, "unplug/replug is
//! survived and reported").

use std::time::Duration;

use serde::{Deserialize, Serialize};

/// Default delay before the first reconnect attempt.
pub const DEFAULT_INITIAL_DELAY: Duration = Duration::from_millis(250);
/// Default growth factor between attempts.
pub const DEFAULT_BACKOFF_MULTIPLIER: f64 = 2.0;
/// Default longest delay between attempts.
pub const DEFAULT_MAX_DELAY: Duration = Duration::from_secs(10);

/// When to retry after a disconnect: attempt `n` (1-based) waits
/// `min(initial_delay · multiplierⁿ⁻¹, max_delay)` after the previous failure.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ReconnectPolicy {
    /// Delay before attempt 1.
    pub initial_delay: Duration,
    /// Factor applied per further attempt (values below 1 are treated as 1).
    pub multiplier: f64,
    /// Upper bound on any delay.
    pub max_delay: Duration,
}

impl Default for ReconnectPolicy {
    fn default() -> Self {
        Self {
            initial_delay: DEFAULT_INITIAL_DELAY,
            multiplier: DEFAULT_BACKOFF_MULTIPLIER,
            max_delay: DEFAULT_MAX_DELAY,
        }
    }
}

impl ReconnectPolicy {
    /// Delay before attempt `attempt` (1-based; 0 is treated as 1). Pure, saturating: never
    /// overflows for huge attempt numbers, never exceeds `max_delay`.
    pub fn delay_for_attempt(&self, attempt: u32) -> Duration {
        let exponent = attempt.saturating_sub(1);
        let multiplier = if self.multiplier.is_finite() { self.multiplier.max(1.0) } else { 1.0 };
        let max_s = self.max_delay.as_secs_f64();
        let delay_s = self.initial_delay.as_secs_f64() * multiplier.powf(f64::from(exponent));
        if !delay_s.is_finite() || delay_s >= max_s {
            self.max_delay
        } else {
            Duration::from_secs_f64(delay_s.max(0.0))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_then_caps() {
        let p = ReconnectPolicy::default();
        assert_eq!(p.delay_for_attempt(0), Duration::from_millis(250));
        assert_eq!(p.delay_for_attempt(1), Duration::from_millis(250));
        assert_eq!(p.delay_for_attempt(2), Duration::from_millis(500));
        assert_eq!(p.delay_for_attempt(3), Duration::from_millis(1000));
        assert_eq!(p.delay_for_attempt(6), Duration::from_millis(8000));
        assert_eq!(p.delay_for_attempt(7), Duration::from_secs(10));
        assert_eq!(p.delay_for_attempt(u32::MAX), Duration::from_secs(10));
    }

    #[test]
    fn degenerate_multipliers_are_constant() {
        let p = ReconnectPolicy { multiplier: 0.5, ..ReconnectPolicy::default() };
        assert_eq!(p.delay_for_attempt(5), Duration::from_millis(250));
        let p = ReconnectPolicy { multiplier: f64::NAN, ..ReconnectPolicy::default() };
        assert_eq!(p.delay_for_attempt(5), Duration::from_millis(250));
        let p = ReconnectPolicy { max_delay: Duration::from_millis(100), ..Default::default() };
        assert_eq!(p.delay_for_attempt(1), Duration::from_millis(100));
    }
}
