//! The binary's log subscriber: `tracing` events of the daemon, server, store and camera as
//! one line each on stderr (systemd's journal reads it), filtered by `RUST_LOG`
//! (`target=level,…` directives, [`Targets`] syntax; default [`DEFAULT_LOG_FILTER`]).
//!
//! Levels follow rerun's rule: ERROR = data lost, WARN = recoverable, INFO = lifecycle,
//! DEBUG/TRACE = per request / per frame. Under systemd (`JOURNAL_STREAM` names our stderr)
//! each line starts with its sd-daemon level prefix (`<3>` error … `<7>` debug, sd-daemon(3))
//! and carries no timestamp (the journal has its own), so `journalctl -p warning` works.

use std::str::FromStr;

use tracing::{Event, Level, Subscriber};
use tracing_subscriber::filter::Targets;
use tracing_subscriber::fmt::format::{DefaultFields, Format, Full, Writer};
use tracing_subscriber::fmt::time::SystemTime;
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::registry::LookupSpan;
use tracing_subscriber::util::SubscriberInitExt;

/// The environment variable with the filter directives.
pub const LOG_FILTER_ENV: &str = "RUST_LOG";
/// Filter without `RUST_LOG` (or with an unparsable one).
pub const DEFAULT_LOG_FILTER: &str = "info";
/// Set by systemd to `<device>:<inode>` (decimal) of the journal stream on stdout/stderr.
pub const JOURNAL_STREAM_ENV: &str = "JOURNAL_STREAM";

/// The sd-daemon(3) syslog priority of a level: `<3>` error, `<4>` warning, `<6>` info,
/// `<7>` debug (trace too: syslog has nothing finer).
pub fn sd_daemon_prefix(level: Level) -> &'static str {
    match level {
        Level::ERROR => "<3>",
        Level::WARN => "<4>",
        Level::INFO => "<6>",
        _ => "<7>",
    }
}

/// `JOURNAL_STREAM`'s `<device>:<inode>`, if it parses.
pub fn parse_journal_stream(value: &str) -> Option<(u64, u64)> {
    let (dev, ino) = value.trim().split_once(':')?;
    Some((dev.parse().ok()?, ino.parse().ok()?))
}

/// Whether stderr is the journal stream systemd names in `JOURNAL_STREAM` (a child that
/// inherited the variable but writes elsewhere gets plain lines).
#[cfg(unix)]
pub fn to_journal() -> bool {
    use std::os::fd::AsFd;
    use std::os::unix::fs::MetadataExt;
    let Some(want) =
        std::env::var(JOURNAL_STREAM_ENV).ok().as_deref().and_then(parse_journal_stream)
    else {
        return false;
    };
    let Ok(fd) = std::io::stderr().as_fd().try_clone_to_owned() else { return false };
    std::fs::File::from(fd).metadata().is_ok_and(|m| (m.dev(), m.ino()) == want)
}

#[cfg(not(unix))]
pub fn to_journal() -> bool {
    false
}

/// The filter of `RUST_LOG`, or [`DEFAULT_LOG_FILTER`] (with a note why) when it is unset or
/// does not parse.
fn filter() -> (Targets, Option<String>) {
    let default = || Targets::from_str(DEFAULT_LOG_FILTER).unwrap_or_default();
    match std::env::var(LOG_FILTER_ENV) {
        Ok(text) => match Targets::from_str(&text) {
            Ok(t) => (t, None),
            Err(e) => (default(), Some(format!("ignoring {LOG_FILTER_ENV}={text:?}: {e}"))),
        },
        Err(_) => (default(), None),
    }
}

/// [`Format`] with the sd-daemon level prefix in front of every line.
struct JournalFormat(Format<Full, ()>);

impl<S, N> FormatEvent<S, N> for JournalFormat
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
{
    fn format_event(
        &self,
        ctx: &FmtContext<'_, S, N>,
        mut writer: Writer<'_>,
        event: &Event<'_>,
    ) -> std::fmt::Result {
        writer.write_str(sd_daemon_prefix(*event.metadata().level()))?;
        self.0.format_event(ctx, writer, event)
    }
}

/// An error and its causes as one line, `outer: cause: …`, each cause once: a cause whose
/// text the message before it already contains (an error that embeds its source in its own
/// message) is left out.
pub fn error_chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    let mut last = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !last.contains(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
        last = text;
    }
    out
}

/// Installs the subscriber (once, at start-up of the binary).
pub fn init() {
    let (targets, note) = filter();
    let layer = tracing_subscriber::fmt::layer().with_writer(std::io::stderr).with_ansi(false);
    let registry = tracing_subscriber::registry().with(targets);
    let installed = if to_journal() {
        let format = JournalFormat(Format::default().without_time());
        registry.with(layer.event_format(format).fmt_fields(DefaultFields::new())).try_init()
    } else {
        let format: Format<Full, SystemTime> = Format::default();
        registry.with(layer.event_format(format)).try_init()
    };
    if let (Ok(()), Some(note)) = (installed, note) {
        tracing::warn!("{note}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue #16 item 9: a cause printed in its outer message is not printed again.
    #[test]
    fn each_cause_is_printed_once() {
        #[derive(Debug, thiserror::Error)]
        #[error("opening x: {0}")]
        struct Embeds(#[source] std::io::Error);
        let io = || std::io::Error::other("No space left on device");
        let e = anyhow::Error::new(Embeds(io())).context("starting");
        assert_eq!(error_chain(&e), "starting: opening x: No space left on device");
        let e = anyhow::Error::new(io()).context("opening y");
        assert_eq!(error_chain(&e), "opening y: No space left on device");
    }

    #[test]
    fn journal_stream_parses_device_and_inode() {
        assert_eq!(parse_journal_stream("8:12345"), Some((8, 12345)));
        assert_eq!(parse_journal_stream(" 0:1\n"), Some((0, 1)));
        assert_eq!(parse_journal_stream("8"), None);
        assert_eq!(parse_journal_stream("x:1"), None);
    }

    #[test]
    fn levels_map_to_sd_daemon_priorities() {
        let got: Vec<&str> = [Level::ERROR, Level::WARN, Level::INFO, Level::DEBUG, Level::TRACE]
            .into_iter()
            .map(sd_daemon_prefix)
            .collect();
        assert_eq!(got, ["<3>", "<4>", "<6>", "<7>", "<7>"]);
    }

    #[test]
    fn the_default_filter_passes_info_and_drops_debug() {
        let t = Targets::from_str(DEFAULT_LOG_FILTER).unwrap();
        assert!(t.would_enable("glint::server::daemon", &Level::INFO));
        assert!(!t.would_enable("glint::server::daemon", &Level::DEBUG));
    }
}
