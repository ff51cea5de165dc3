//! The lines of `canav dbc decode`: one JSON object or one CSV row per decoded frame, appended
//! into one buffer that is handed to the output in 64 KiB writes.
//!
//! jsonl: `{"t":1436509052.249713,"bus":"can0","id":464,"message":"WHEEL_SPEEDS","signals":{"WHEEL_SPEED_FL":28.86,...}}`
//! (t with 6 decimals, id in decimal, signal values as `Display` prints them, non-finite as
//! `null`, value-table names as strings with `--choices`).
//! csv: `1436509052.249713,can0,1D0,WHEEL_SPEEDS,WHEEL_SPEED_FL=28.86,...` under the header
//! `t,bus,id,message,signals` (id in hex as candump writes it; a value-table name is quoted,
//! `"NAME=text"`, because it may hold commas).

use std::io::{self, Write};

use super::num::{push_fixed6, push_hex_upper, push_u64, F64TextMemo};
use crate::bus::CanFrame;
use crate::dbc::Message;

/// Output format of [`DecodedWriter`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Jsonl,
    Csv,
}

/// Header line of the CSV format.
pub const CSV_HEADER: &[u8] = b"t,bus,id,message,signals\n";

const FLUSH_AT: usize = 1 << 16;

/// Writes decoded frames as JSONL or CSV lines.
pub struct DecodedWriter<W: Write> {
    out: W,
    buf: Vec<u8>,
    format: Format,
    choices: bool,
    values: F64TextMemo,
}

impl<W: Write> DecodedWriter<W> {
    /// `choices`: print value-table (`VAL_`) names instead of numbers where the DBC has one.
    /// The CSV header is written first.
    pub fn new(out: W, format: Format, choices: bool) -> Self {
        let mut buf = Vec::with_capacity(FLUSH_AT + 4096);
        if format == Format::Csv {
            buf.extend_from_slice(CSV_HEADER);
        }
        Self {
            out,
            buf,
            format,
            choices,
            values: F64TextMemo::default(),
        }
    }

    /// One line for a frame of message `m` decoded into `values` (`(signal index, value)`, as
    /// [`Message::decode`] gives them).
    pub fn frame(&mut self, f: &CanFrame, m: &Message, values: &[(usize, f64)]) -> io::Result<()> {
        match self.format {
            Format::Jsonl => self.jsonl(f, m, values),
            Format::Csv => self.csv(f, m, values),
        }
        if self.buf.len() >= FLUSH_AT {
            self.out.write_all(&self.buf)?;
            self.buf.clear();
        }
        Ok(())
    }

    /// Writes what is buffered and flushes the output; returns it.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.write_all(&self.buf)?;
        self.buf.clear();
        self.out.flush()?;
        Ok(self.out)
    }

    fn choice<'m>(&self, m: &'m Message, f: &CanFrame, i: usize) -> Option<&'m str> {
        if !self.choices {
            return None;
        }
        let s = m.signals().get(i)?;
        if s.value_names().is_empty() {
            return None;
        }
        s.raw_bits(f.data())
            .and_then(|b| s.value_name(s.raw_value(b)))
    }

    fn jsonl(&mut self, f: &CanFrame, m: &Message, values: &[(usize, f64)]) {
        self.buf.extend_from_slice(b"{\"t\":");
        push_fixed6(&mut self.buf, f.t);
        self.buf.extend_from_slice(b",\"bus\":");
        push_json_str(&mut self.buf, &f.bus);
        self.buf.extend_from_slice(b",\"id\":");
        push_u64(&mut self.buf, u64::from(f.id));
        self.buf.extend_from_slice(b",\"message\":");
        push_json_str(&mut self.buf, m.name());
        self.buf.extend_from_slice(b",\"signals\":{");
        for (k, &(i, v)) in values.iter().enumerate() {
            if k > 0 {
                self.buf.push(b',');
            }
            let name = m.signals().get(i).map_or("", |s| s.name());
            push_json_str(&mut self.buf, name);
            self.buf.push(b':');
            match self.choice(m, f, i) {
                Some(text) => push_json_str(&mut self.buf, text),
                None if v.is_finite() => self.values.push(&mut self.buf, v),
                None => self.buf.extend_from_slice(b"null"),
            }
        }
        self.buf.extend_from_slice(b"}}\n");
    }

    fn csv(&mut self, f: &CanFrame, m: &Message, values: &[(usize, f64)]) {
        push_fixed6(&mut self.buf, f.t);
        self.buf.push(b',');
        self.buf.extend_from_slice(f.bus.as_bytes());
        self.buf.push(b',');
        push_hex_upper(&mut self.buf, f.id, if f.extended { 8 } else { 3 });
        self.buf.push(b',');
        self.buf.extend_from_slice(m.name().as_bytes());
        for &(i, v) in values {
            let name = m.signals().get(i).map_or("", |s| s.name());
            match self.choice(m, f, i) {
                Some(text) => {
                    self.buf.extend_from_slice(b",\"");
                    self.buf.extend_from_slice(name.as_bytes());
                    self.buf.push(b'=');
                    for part in text.split('"').enumerate() {
                        if part.0 > 0 {
                            self.buf.extend_from_slice(b"\"\"");
                        }
                        self.buf.extend_from_slice(part.1.as_bytes());
                    }
                    self.buf.push(b'"');
                }
                None => {
                    self.buf.push(b',');
                    self.buf.extend_from_slice(name.as_bytes());
                    self.buf.push(b'=');
                    self.values.push(&mut self.buf, v);
                }
            }
        }
        self.buf.push(b'\n');
    }
}

/// Appends `s` as a JSON string: `"` and `\` escaped, control characters as `\n`, `\r`, `\t`
/// or `\u00XX`, everything else (including non-ASCII) as is.
pub fn push_json_str(buf: &mut Vec<u8>, s: &str) {
    buf.push(b'"');
    let bytes = s.as_bytes();
    let mut start = 0;
    for (i, &b) in bytes.iter().enumerate() {
        let esc: &[u8] = match b {
            b'"' => b"\\\"",
            b'\\' => b"\\\\",
            b'\n' => b"\\n",
            b'\r' => b"\\r",
            b'\t' => b"\\t",
            0..=0x1F => b"",
            _ => continue,
        };
        buf.extend_from_slice(&bytes[start..i]);
        if esc.is_empty() {
            const HEX: &[u8; 16] = b"0123456789abcdef";
            buf.extend_from_slice(b"\\u00");
            buf.push(HEX[usize::from(b >> 4)]);
            buf.push(HEX[usize::from(b & 0xF)]);
        } else {
            buf.extend_from_slice(esc);
        }
        start = i + 1;
    }
    buf.extend_from_slice(&bytes[start..]);
    buf.push(b'"');
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_strings_escape_like_serde_json() {
        for s in [
            "WHEEL_SPEED_FL",
            "a\"b\\c",
            "line\nbreak\r\t",
            "\u{1}\u{1f}",
            "ünï €",
            "",
        ] {
            let mut b = Vec::new();
            push_json_str(&mut b, s);
            let text = String::from_utf8(b).unwrap();
            assert_eq!(serde_json::from_str::<String>(&text).unwrap(), s, "{text}");
        }
        let mut b = Vec::new();
        push_json_str(&mut b, "\u{1}");
        assert_eq!(b, b"\"\\u0001\"");
    }
}
