//! Error messages fit to print: values from untrusted files and scenes can
//! be any length and any number, so every message is made readable here
//! before it reaches the terminal (`docs/robustness.md`, "Messages").

/// Longest run of non-blank characters an error line shows whole; longer
/// runs (a 5,000-character path) keep their start and end around an ellipsis.
pub const MAX_WORD_CHARS: usize = 160;

/// `text` cut to at most `max` characters, keeping its start and end
/// around "…" (the end of a path names the file).
pub fn cut(text: &str, max: usize) -> String {
    let n = text.chars().count();
    if n <= max {
        return text.to_string();
    }
    let head = (max.saturating_sub(1)) * 2 / 3;
    let tail = max.saturating_sub(1) - head;
    let start: String = text.chars().take(head).collect();
    let end: String = text.chars().skip(n - tail).collect();
    format!("{start}…{end}")
}

/// A number as a person reads it: plain when moderate (`0.25`, `4096`),
/// scientific with three significant digits when very large or very small
/// (`1e300`, not a 301-digit integer).
pub fn number(x: f64) -> String {
    let a = x.abs();
    if x.is_finite() && a != 0.0 && !(1e-4..1e6).contains(&a) {
        let s = format!("{x:.2e}");
        // 1.00e300 → 1e300, 2.50e-7 → 2.5e-7
        match s.split_once('e') {
            Some((m, e)) => {
                let m = if m.contains('.') { m.trim_end_matches('0').trim_end_matches('.') } else { m };
                format!("{m}e{e}")
            }
            None => s,
        }
    } else {
        format!("{x}")
    }
}

/// A size in bytes as a person reads it: `512 bytes`, `36.0 MiB`, `8.0 GiB`.
pub fn bytes(n: u64) -> String {
    if n == u64::MAX {
        return "unlimited".to_string();
    }
    const UNITS: [&str; 5] = ["KiB", "MiB", "GiB", "TiB", "PiB"];
    if n < 1024 {
        return format!("{n} bytes");
    }
    let mut v = n as f64 / 1024.0;
    let mut unit = 0;
    while v >= 1024.0 && unit + 1 < UNITS.len() {
        v /= 1024.0;
        unit += 1;
    }
    format!("{v:.1} {}", UNITS[unit])
}

/// The whole error chain on one line: each context once (a context that
/// repeats the one before it is dropped), control characters removed, long
/// runs of characters cut, and long runs of digits in scientific notation.
pub fn error_line(e: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if parts.last().is_some_and(|p| *p == text) {
            continue;
        }
        // A cause that already ends with the context before it (an error
        // message that carries its own "reading X:" prefix).
        if let Some(last) = parts.last() {
            if text.starts_with(&format!("{last}: ")) {
                parts.pop();
            }
        }
        parts.push(text);
    }
    tidy(&parts.join(": "))
}

/// Control characters (but line breaks) to spaces, trailing blanks
/// dropped, and each over-long word or digit run made short. Spacing inside
/// a line is kept: toml's errors point at a column with a caret.
pub fn tidy(text: &str) -> String {
    text.lines()
        .map(|line| {
            let mut out = String::new();
            let mut word = String::new();
            for c in line.chars().map(|c| if c.is_control() { ' ' } else { c }) {
                if c.is_whitespace() {
                    out.push_str(&cut(&short_digits(&word), MAX_WORD_CHARS));
                    word.clear();
                    out.push(c);
                } else {
                    word.push(c);
                }
            }
            out.push_str(&cut(&short_digits(&word), MAX_WORD_CHARS));
            out.trim_end().to_string()
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Runs of 16 or more digits (an f64 printed in full, `1000…0.0`) in
/// scientific notation; everything else as it was.
fn short_digits(word: &str) -> String {
    let mut out = String::new();
    let mut run = String::new();
    let flush = |run: &mut String, out: &mut String| {
        let digits = run.chars().filter(char::is_ascii_digit).count();
        match run.parse::<f64>() {
            Ok(v) if digits >= 16 => out.push_str(&number(v)),
            _ => out.push_str(run),
        }
        run.clear();
    };
    for c in word.chars() {
        if c.is_ascii_digit() || (c == '.' && !run.is_empty() && !run.contains('.')) {
            run.push(c);
        } else {
            flush(&mut run, &mut out);
            out.push(c);
        }
    }
    flush(&mut run, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_values_are_cut_and_large_numbers_are_scientific() {
        let long = format!("/tmp/{}/cloud.vdb", "a".repeat(5000));
        let c = cut(&long, 60);
        assert_eq!(c.chars().count(), 60);
        assert!(c.starts_with("/tmp/aaa") && c.ends_with("cloud.vdb") && c.contains('…'));
        assert_eq!(number(1e300), "1e300");
        assert_eq!(number(4294967295.0), "4.29e9");
        assert_eq!(number(2.5e-7), "2.5e-7");
        assert_eq!(number(0.25), "0.25");
        assert_eq!(number(4096.0), "4096");
        assert_eq!(bytes(8 << 30), "8.0 GiB");
        assert_eq!(bytes(100), "100 bytes");
        let printed = format!("lattice.size = {}", 1e300);
        assert_eq!(tidy(&printed), "lattice.size = 1e300");
        assert_eq!(tidy("byte 12345 of 4096"), "byte 12345 of 4096");
    }

    #[test]
    fn a_context_is_said_once() {
        let e = anyhow::anyhow!("RuntimeError: short read")
            .context("reading grid 'density' of x.vdb")
            .context("reading grid 'density' of x.vdb");
        assert_eq!(error_line(&e), "reading grid 'density' of x.vdb: RuntimeError: short read");
        let e = anyhow::anyhow!("reading x.vdb: bad").context("reading x.vdb");
        assert_eq!(error_line(&e), "reading x.vdb: bad");
    }
}
