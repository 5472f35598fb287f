//! Every process's messages through `tracing`. `RUST_LOG` chooses what shows, else the verbosity
//! (`-v` debug, `-vv` trace, `-q` warnings and errors only). Warnings and errors go to stderr as
//! `warning: …` and `error: …`, the rest to stdout, one line each. A launched child's lines get its
//! `[name]` and its file (`<out>/logs/<name>.log`) from the launcher, which reads its pipes.

use std::fmt;

use tracing::{Event, Level, Subscriber};
use tracing_subscriber::EnvFilter;
use tracing_subscriber::fmt::format::Writer;
use tracing_subscriber::fmt::writer::MakeWriterExt;
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::prelude::*;
use tracing_subscriber::registry::LookupSpan;

/// How much to show: -1 quiet, 0 normal, 1 debug, 2 trace.
pub type Verbosity = i8;

/// The filter when `RUST_LOG` is not set: this program's crates at the verbosity, every other
/// crate (Zenoh, iceoryx2, the Foxglove SDK) at warnings unless asked for more.
pub fn default_filter(verbosity: Verbosity, own_crates: &[&str]) -> String {
    let (own, others) = match verbosity {
        i8::MIN..=-1 => ("warn", "warn"),
        0 => ("info", "warn"),
        1 => ("debug", "warn"),
        _ => ("trace", "info"),
    };
    let mut f = others.to_string();
    for c in own_crates {
        f.push_str(&format!(",{c}={own}"));
    }
    f
}

/// One line per event: an optional `[prefix] `, the level as a word where it matters, the message
/// and its fields.
struct Lines {
    prefix: Option<&'static str>,
}

impl<S, N> FormatEvent<S, N> for Lines
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
{
    fn format_event(&self, ctx: &FmtContext<'_, S, N>, mut w: Writer<'_>, event: &Event<'_>) -> fmt::Result {
        if let Some(p) = self.prefix {
            write!(w, "[{p}] ")?;
        }
        match *event.metadata().level() {
            Level::ERROR => write!(w, "error: ")?,
            Level::WARN => write!(w, "warning: ")?,
            Level::INFO => {}
            Level::DEBUG => write!(w, "debug: ")?,
            Level::TRACE => write!(w, "trace: ")?,
        }
        ctx.format_fields(w.by_ref(), event)?;
        writeln!(w)
    }
}

/// Installs the subscriber of this process; a second call changes nothing. A closed pipe
/// (`asn run | head`) drops lines silently.
pub fn init(verbosity: Verbosity, prefix: Option<&'static str>, own_crates: &[&str]) {
    init_with(verbosity, prefix, own_crates, &[]);
}

/// Like `init`, with `directives` (e.g. `some_crate=error`) after the default filter's, for libraries
/// whose warnings are noise to this program's users.
pub fn init_with(verbosity: Verbosity, prefix: Option<&'static str>, own_crates: &[&str], directives: &[&str]) {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        let mut f = default_filter(verbosity, own_crates);
        for d in directives {
            f.push(',');
            f.push_str(d);
        }
        EnvFilter::new(f)
    });
    let writer = std::io::stderr.with_max_level(Level::WARN).or_else(std::io::stdout);
    let lines = tracing_subscriber::fmt::layer()
        .with_writer(writer)
        .event_format(Lines { prefix })
        .log_internal_errors(false);
    let _ = tracing_subscriber::registry().with(filter).with(lines).try_init();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_filter_keeps_other_crates_at_warnings_until_trace() {
        assert_eq!(
            default_filter(0, &["asn", "asn_onboard"]),
            "warn,asn=info,asn_onboard=info"
        );
        assert_eq!(default_filter(-1, &["asn"]), "warn,asn=warn");
        assert_eq!(default_filter(1, &["asn"]), "warn,asn=debug");
        assert_eq!(default_filter(2, &["asn"]), "info,asn=trace");
        for v in [-1, 0, 1, 2, 5] {
            assert!(EnvFilter::try_new(default_filter(v, &["asn", "asn_runtime"])).is_ok());
        }
    }
}
