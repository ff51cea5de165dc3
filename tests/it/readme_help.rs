//! The README's command table and the binary's `--help` agree: every (sub)command that `--help`
//! lists, at any depth (`canav dbc decode`), has exactly one row in the table under
//! `## Commands`, every long flag of its `--help` appears in that row, and every flag the row
//! mentions exists. Generic on purpose: a command or flag added later without a README row
//! fails here.

use std::collections::BTreeSet;
use std::process::Command;

use crate::common::root;

fn help(path: &[String]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_canav"))
        .args(path)
        .arg("--help")
        .env("NO_COLOR", "1")
        .output()
        .unwrap();
    assert!(out.status.success(), "canav {path:?} --help failed");
    String::from_utf8(out.stdout).unwrap()
}

/// The lines of a clap help section (`Commands:`, `Options:`), up to the next heading.
fn section<'a>(text: &'a str, heading: &str) -> Vec<&'a str> {
    let mut lines = text.lines();
    if !lines.any(|l| l.trim_end() == heading) {
        return Vec::new();
    }
    lines
        .take_while(|l| l.is_empty() || l.starts_with(' '))
        .collect()
}

/// Subcommand names listed under `Commands:` (clap's own `help` excluded).
fn subcommands(text: &str) -> Vec<String> {
    section(text, "Commands:")
        .into_iter()
        .filter(|l| l.starts_with("  ") && !l.starts_with("   "))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|n| *n != "help")
        .map(str::to_string)
        .collect()
}

/// Long flags listed under `Options:` (`--help`/`--version` excluded). Flag lines are indented
/// by at most 6 spaces (`  -c, --config` or `      --json`); descriptions by more.
fn long_flags(text: &str) -> BTreeSet<String> {
    section(text, "Options:")
        .into_iter()
        .filter(|l| l.len() - l.trim_start().len() <= 6)
        .flat_map(flags_in)
        .filter(|f| f != "--help" && f != "--version")
        .collect()
}

/// Every `--flag` token in `s`.
fn flags_in(s: &str) -> Vec<String> {
    let b = s.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i + 2 < b.len() {
        let starts = b[i] == b'-'
            && b[i + 1] == b'-'
            && b[i + 2].is_ascii_lowercase()
            && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'-'));
        if starts {
            let mut j = i + 2;
            while j < b.len()
                && (b[j].is_ascii_lowercase() || b[j].is_ascii_digit() || b[j] == b'-')
            {
                j += 1;
            }
            out.push(s[i..j].to_string());
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

/// The first cells of the rows of the table under `## Commands`.
fn readme_rows() -> Vec<String> {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let mut in_section = false;
    let mut rows = Vec::new();
    for l in readme.lines() {
        if l.starts_with("## ") {
            in_section = l.trim() == "## Commands";
            continue;
        }
        if !in_section {
            continue;
        }
        if let Some(cell) = l.strip_prefix("| `canav ") {
            // The first cell ends at the first `|` that is not escaped as `\|`.
            let mut end = cell.len();
            let b = cell.as_bytes();
            for k in 0..b.len() {
                if b[k] == b'|' && (k == 0 || b[k - 1] != b'\\') {
                    end = k;
                    break;
                }
            }
            rows.push(format!(
                "canav {}",
                cell[..end].trim().trim_end_matches('`')
            ));
        }
    }
    rows
}

/// Whether a README row documents the command `canav <path>` (the words after `canav` up to
/// the first option or placeholder are exactly `path`).
fn row_is(row: &str, path: &[String]) -> bool {
    let words: Vec<&str> = row
        .split_whitespace()
        .skip(1)
        .take_while(|w| {
            w.chars()
                .next()
                .is_some_and(|c| c.is_ascii_lowercase() || c.is_ascii_digit())
        })
        .collect();
    words == path.iter().map(String::as_str).collect::<Vec<_>>()
}

#[test]
fn readme_command_table_matches_help() {
    let rows = readme_rows();
    assert!(
        rows.len() >= 5,
        "no command table under ## Commands: {rows:?}"
    );
    let mut problems = Vec::new();
    let mut queue: Vec<Vec<String>> = vec![Vec::new()];
    let mut leaves = 0;
    while let Some(path) = queue.pop() {
        let text = help(&path);
        let subs = subcommands(&text);
        let flags = long_flags(&text);
        let name = format!("canav {}", path.join(" "));
        for s in &subs {
            let mut p = path.clone();
            p.push(s.clone());
            queue.push(p);
        }
        let mine: Vec<&String> = rows.iter().filter(|r| row_is(r, &path)).collect();
        if subs.is_empty() {
            leaves += 1;
            match mine.len() {
                0 => problems.push(format!("`{name}` has no row in the README command table")),
                1 => {
                    let row = mine[0];
                    let in_row: BTreeSet<String> = flags_in(row).into_iter().collect();
                    for f in flags.difference(&in_row) {
                        problems.push(format!("`{name} --help` has {f}, its README row does not"));
                    }
                    for f in in_row.difference(&flags) {
                        problems.push(format!(
                            "the README row of `{name}` has {f}, its --help does not"
                        ));
                    }
                }
                n => problems.push(format!(
                    "`{name}` has {n} README rows; keep one per command"
                )),
            }
        } else {
            // A command with subcommands: its own flags (if any) must be in each child's row.
            for f in &flags {
                let children: Vec<&String> = rows
                    .iter()
                    .filter(|r| {
                        subs.iter().any(|s| {
                            let mut p = path.clone();
                            p.push(s.clone());
                            row_is(r, &p)
                        })
                    })
                    .collect();
                if !children.iter().all(|r| flags_in(r).contains(f)) {
                    problems.push(format!(
                        "`{name}` has {f}, not every README row under it does"
                    ));
                }
            }
        }
    }
    // The table has no rows for commands that do not exist.
    for r in &rows {
        let words: Vec<String> = r
            .split_whitespace()
            .skip(1)
            .take_while(|w| w.chars().next().is_some_and(|c| c.is_ascii_lowercase()))
            .map(str::to_string)
            .collect();
        let parent = &words[..words.len().saturating_sub(1)];
        if let Some(last) = words.last() {
            if !subcommands(&help(parent)).contains(last) {
                problems.push(format!("README row `{r}`: no such command"));
            }
        }
    }
    assert!(leaves >= 7, "only {leaves} commands found in --help");
    assert!(
        problems.is_empty(),
        "README vs --help:\n  {}",
        problems.join("\n  ")
    );
}

#[test]
fn help_parsers_see_what_clap_prints() {
    // Independent expectation: the flags of `canav eval` as declared in src/cmd/eval.rs.
    let flags = long_flags(&help(&["eval".to_string()]));
    let want: BTreeSet<String> = [
        "--solution",
        "--truth",
        "--outage",
        "--outages-file",
        "--json",
        "--plot",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    assert_eq!(flags, want);
    assert_eq!(
        subcommands(&help(&["dbc".to_string()])),
        ["decode", "check"]
    );
    assert_eq!(
        flags_in("`canav x --a-b FILE [--c2\\|--d]` x--no"),
        ["--a-b", "--c2", "--d"]
    );
}
