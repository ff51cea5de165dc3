//! A direct reader of the DBC statements [`super::load`] uses, in front of `can-dbc`.
//!
//! `can-dbc` parses with a `pest` grammar at ≈ 640 instructions a byte: 16 M instructions
//! (≈ 3 ms) for the 25 KB RAV4 powertrain DBC, a tenth of what `canav dbc decode` then spends
//! on the ×10 RAV4 log (docs/performance.md, "Eleventh round"). This reader builds the same
//! `can_dbc::Dbc` fields that `load` reads — messages with their signals (`BO_`, `SG_`),
//! comments (`CM_`), value descriptions (`VAL_`), extended value types (`SIG_VALTYPE_`) and
//! extended multiplexing (`SG_MUL_VAL_`) — by one scan of the text, token by token as
//! `can-dbc`'s grammar reads them (its `number`, `ident`, `quoted_str`, whitespace and `//`
//! comment rules; the same string and number conversions), and steps over the statements `load`
//! does not read (`VERSION`, `NS_`, `BS_`, `BU_`, `BA_*`, `VAL_TABLE_`, `BO_TX_BU_`,
//! `SIG_GROUP_`, `EV_`, `ENVVAR_DATA_`). Anything else, or any token it does not expect, makes
//! it give up (`None`), and the file goes to `can-dbc` as before: the grammar's reference
//! parser stays the authority on every file this reader does not take. One difference is
//! deliberate: the statements stepped over are only read to their end (`;` or line), not
//! checked, so a file whose only fault is, say, a malformed `BA_` attribute line loads here
//! where `can-dbc` refuses it.
//! `tests::agrees_with_can_dbc_on_every_dbc_file` compares both on every DBC file of the
//! repository (and of `../shared`); the fields `load` does not read are left empty here.

use std::str::FromStr;

use can_dbc::{
    ByteOrder, Comment, ExtendedMultiplex, ExtendedMultiplexMapping, Message, MessageId,
    MultiplexIndicator, NumericValue, Signal, SignalExtendedValueType, SignalExtendedValueTypeList,
    ValDescription, ValueDescription, ValueType, Version,
};

/// The fields of a `can_dbc::Dbc` that `load` reads, or `None` (see the module doc).
pub(super) fn read(text: &str) -> Option<can_dbc::Dbc> {
    let mut c = Cur {
        s: text.as_bytes(),
        i: 0,
    };
    let mut out = Parts::default();
    loop {
        c.blank_lines();
        if c.at_end() {
            break;
        }
        let kw = c.keyword()?;
        match kw {
            "VERSION" => {
                c.quoted()?;
                c.end_of_line()?;
            }
            "NS_" | "BU_" => c.skip_block()?,
            "BS_" => c.skip_line(),
            "BO_" => out.messages.push(message(&mut c)?),
            "CM_" => out.comments.push(comment(&mut c)?),
            "VAL_" => out.value_descriptions.push(value_description(&mut c)?),
            "SIG_VALTYPE_" => out.valtypes.push(valtype(&mut c)?),
            "SG_MUL_VAL_" => out.extended_mux.push(extended_mux(&mut c)?),
            "BA_DEF_" | "BA_" | "BA_DEF_DEF_" | "BA_DEF_REL_" | "BA_REL_" | "BA_DEF_DEF_REL_"
            | "VAL_TABLE_" | "BO_TX_BU_" | "SIG_GROUP_" | "EV_" | "ENVVAR_DATA_" => {
                c.skip_statement()?
            }
            _ => return None,
        }
    }
    Some(can_dbc::Dbc {
        version: Version::default(),
        new_symbols: vec![],
        bit_timing: None,
        nodes: vec![],
        value_tables: vec![],
        messages: out.messages,
        message_transmitters: vec![],
        environment_variables: vec![],
        environment_variable_data: vec![],
        signal_types: vec![],
        comments: out.comments,
        attribute_definitions: vec![],
        relation_attribute_definitions: vec![],
        attribute_defaults: vec![],
        relation_attribute_defaults: vec![],
        relation_attribute_values: vec![],
        attribute_values_database: vec![],
        attribute_values_node: vec![],
        attribute_values_message: vec![],
        attribute_values_signal: vec![],
        attribute_values_env: vec![],
        value_descriptions: out.value_descriptions,
        signal_type_refs: vec![],
        signal_groups: vec![],
        signal_extended_value_type_list: out.valtypes,
        extended_multiplex: out.extended_mux,
    })
}

#[derive(Default)]
struct Parts {
    messages: Vec<Message>,
    comments: Vec<Comment>,
    value_descriptions: Vec<ValueDescription>,
    valtypes: Vec<SignalExtendedValueTypeList>,
    extended_mux: Vec<ExtendedMultiplex>,
}

/// `BO_ <id> <name>: <size> <transmitter>` and the `SG_` lines under it.
fn message(c: &mut Cur) -> Option<Message> {
    let id = message_id(c)?;
    let name = c.ident_ext()?.to_string();
    c.punct(b':')?;
    let size = c.uint()?;
    let transmitter = node_name_or_none(c.ident()?);
    let mut signals = Vec::new();
    // Each signal starts on a line of its own (blank and `//` lines between are allowed).
    loop {
        let save = c.i;
        if !c.newline() {
            break;
        }
        c.blank_lines();
        if c.peek_keyword() != Some("SG_") {
            c.i = save;
            break;
        }
        c.keyword()?;
        signals.push(signal(c)?);
    }
    c.end_of_line()?;
    Some(Message {
        id,
        name,
        size,
        transmitter,
        signals,
    })
}

/// `SG_ <name> [M|m<n>|m<n>M] : <start>|<size>@<0|1><+|-> (<factor>,<offset>) [<min>|<max>]
/// "<unit>" <receiver>[,<receiver>...]` (after the `SG_`).
fn signal(c: &mut Cur) -> Option<Signal> {
    let name = c.ident_ext()?.to_string();
    c.ws();
    let multiplexer_indicator = if c.peek() == Some(b':') {
        MultiplexIndicator::Plain
    } else {
        mux_indicator(c.ident_ext()?)?
    };
    c.punct(b':')?;
    let start_bit = c.uint()?;
    c.punct(b'|')?;
    let size = c.uint()?;
    c.punct(b'@')?;
    let byte_order = match c.byte()? {
        b'0' => ByteOrder::BigEndian,
        b'1' => ByteOrder::LittleEndian,
        _ => return None,
    };
    c.ws();
    let value_type = match c.byte()? {
        b'-' => ValueType::Signed,
        b'+' => ValueType::Unsigned,
        _ => return None,
    };
    c.punct(b'(')?;
    let factor = f64::from_str(c.number()?).ok()?;
    c.punct(b',')?;
    let offset = f64::from_str(c.number()?).ok()?;
    c.punct(b')')?;
    c.punct(b'[')?;
    let min = NumericValue::from_str(c.number()?).ok()?;
    c.punct(b'|')?;
    let max = NumericValue::from_str(c.number()?).ok()?;
    c.punct(b']')?;
    let unit = c.quoted()?.to_string();
    let mut receivers = Vec::new();
    receivers.extend(node_name_or_none(c.ident_ext()?));
    loop {
        c.ws();
        if c.peek() != Some(b',') {
            break;
        }
        c.i += 1;
        receivers.extend(node_name_or_none(c.ident_ext()?));
    }
    Some(Signal {
        name,
        multiplexer_indicator,
        start_bit,
        size,
        byte_order,
        value_type,
        factor,
        offset,
        min,
        max,
        unit,
        receivers,
    })
}

/// `can-dbc`'s `MultiplexIndicator::try_from(&str)` on the grammar's `"M" | "m" ~
/// (multiplexer_id ~ "M"?)?` (with an `int` id).
fn mux_indicator(w: &str) -> Option<MultiplexIndicator> {
    if w == "M" {
        return Some(MultiplexIndicator::Multiplexor);
    }
    let rest = w.strip_prefix('m')?;
    if rest.is_empty() {
        return Some(MultiplexIndicator::Plain);
    }
    let (digits, nested) = match rest.strip_suffix('M') {
        Some(d) => (d, true),
        None => (rest, false),
    };
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let p = digits.parse::<u64>().ok()?;
    Some(if nested {
        MultiplexIndicator::MultiplexorAndMultiplexedSignal(p)
    } else {
        MultiplexIndicator::MultiplexedSignal(p)
    })
}

/// `CM_ [SG_ <id> [<signal>] | BO_ <id> | BU_ <node> | EV_ <var> | <id>] "<text>" [;]`.
fn comment(c: &mut Cur) -> Option<Comment> {
    c.ws();
    let comment = match c.peek()? {
        b'"' => Comment::Plain {
            comment: c.quoted()?.to_string(),
        },
        b'0'..=b'9' => Comment::Message {
            id: message_id(c)?,
            comment: c.quoted()?.to_string(),
        },
        _ => match c.keyword()? {
            "SG_" => {
                let message_id = message_id(c)?;
                c.ws();
                if c.peek() == Some(b'"') {
                    Comment::Message {
                        id: message_id,
                        comment: c.quoted()?.to_string(),
                    }
                } else {
                    Comment::Signal {
                        message_id,
                        name: c.ident_ext()?.to_string(),
                        comment: c.quoted()?.to_string(),
                    }
                }
            }
            "BO_" => Comment::Message {
                id: message_id(c)?,
                comment: c.quoted()?.to_string(),
            },
            "BU_" => Comment::Node {
                name: c.ident_ext()?.to_string(),
                comment: c.quoted()?.to_string(),
            },
            "EV_" => Comment::EnvVar {
                name: c.ident()?.to_string(),
                comment: c.quoted()?.to_string(),
            },
            _ => return None,
        },
    };
    c.ws();
    if c.peek() == Some(b';') {
        c.i += 1;
    }
    c.end_of_line()?;
    Some(comment)
}

/// `VAL_ [<id>] <name> (<int> "<text>")* [;]`.
fn value_description(c: &mut Cur) -> Option<ValueDescription> {
    c.ws();
    let message_id = if c.peek()?.is_ascii_digit() {
        // The grammar tries `message_id` first: digits followed by a space are the id.
        let save = c.i;
        let id = message_id(c)?;
        c.ws();
        if c.peek()
            .is_some_and(|b| b.is_ascii_alphanumeric() || b == b'_')
        {
            Some(id)
        } else {
            c.i = save;
            None
        }
    } else {
        None
    };
    let name = c.ident_ext()?.to_string();
    let mut value_descriptions = Vec::new();
    loop {
        c.ws();
        match c.peek() {
            Some(b';') => {
                c.i += 1;
                break;
            }
            Some(b'-' | b'+' | b'0'..=b'9') => {
                let id = c.int()?;
                let description = c.quoted()?.to_string();
                value_descriptions.push(ValDescription { id, description });
            }
            _ => break,
        }
    }
    c.end_of_line()?;
    Some(match message_id {
        Some(message_id) => ValueDescription::Signal {
            message_id,
            name,
            value_descriptions,
        },
        None => ValueDescription::EnvironmentVariable {
            name,
            value_descriptions,
        },
    })
}

/// `SIG_VALTYPE_ <id> <signal> : <0|1|2> ;`.
fn valtype(c: &mut Cur) -> Option<SignalExtendedValueTypeList> {
    let message_id = message_id(c)?;
    let signal_name = c.ident_ext()?.to_string();
    c.punct(b':')?;
    c.ws();
    let signal_extended_value_type = match c.byte()? {
        b'0' => SignalExtendedValueType::SignedOrUnsignedInteger,
        b'1' => SignalExtendedValueType::IEEEfloat32Bit,
        b'2' => SignalExtendedValueType::IEEEdouble64bit,
        _ => return None,
    };
    c.punct(b';')?;
    c.end_of_line()?;
    Some(SignalExtendedValueTypeList {
        message_id,
        signal_name,
        signal_extended_value_type,
    })
}

/// `SG_MUL_VAL_ <id> <signal> <switch> <lo>-<hi>[, <lo>-<hi>...] ;`.
fn extended_mux(c: &mut Cur) -> Option<ExtendedMultiplex> {
    let message_id = message_id(c)?;
    let signal_name = c.ident_ext()?.to_string();
    let multiplexor_signal_name = c.ident()?.to_string();
    let mut mappings = Vec::new();
    loop {
        let min_value = c.uint()?;
        c.punct(b'-')?;
        let max_value = c.uint()?;
        mappings.push(ExtendedMultiplexMapping {
            min_value,
            max_value,
        });
        c.ws();
        match c.byte()? {
            b',' => continue,
            b';' => break,
            _ => return None,
        }
    }
    c.end_of_line()?;
    Some(ExtendedMultiplex {
        message_id,
        signal_name,
        multiplexor_signal_name,
        mappings,
    })
}

fn message_id(c: &mut Cur) -> Option<MessageId> {
    MessageId::try_from(c.uint()?).ok()
}

/// `can-dbc`'s `node_name_or_none`: Vector's placeholders name no node.
fn node_name_or_none(name: &str) -> Option<String> {
    (!matches!(name, "" | "Vector__XXX" | "VectorXXX" | "VECTOR__XXX")).then(|| name.to_string())
}

/// A position in the text, with the token rules of `can-dbc`'s grammar.
struct Cur<'a> {
    s: &'a [u8],
    i: usize,
}

impl<'a> Cur<'a> {
    fn at_end(&self) -> bool {
        self.i >= self.s.len()
    }

    fn peek(&self) -> Option<u8> {
        self.s.get(self.i).copied()
    }

    fn byte(&mut self) -> Option<u8> {
        let b = self.peek()?;
        self.i += 1;
        Some(b)
    }

    fn text(&self, from: usize) -> Option<&'a str> {
        std::str::from_utf8(self.s.get(from..self.i)?).ok()
    }

    /// The grammar's `WHITESPACE` (space, tab) and `COMMENT` (`//` to the end of the line).
    fn ws(&mut self) {
        loop {
            match self.peek() {
                Some(b' ' | b'\t') => self.i += 1,
                Some(b'/') if self.s.get(self.i + 1) == Some(&b'/') => self.skip_line(),
                _ => return,
            }
        }
    }

    /// One `NEWLINE` (`\n`, `\r\n` or `\r`), after whitespace.
    fn newline(&mut self) -> bool {
        self.ws();
        self.newline_raw()
    }

    /// Whitespace, comments and newlines.
    fn blank_lines(&mut self) {
        while self.newline() {}
        self.ws();
    }

    /// The end of a statement's line: only whitespace or a comment left before the newline
    /// (or the end of the text). The newline itself is left for the next statement.
    fn end_of_line(&mut self) -> Option<()> {
        self.ws();
        match self.peek() {
            None | Some(b'\n' | b'\r') => Some(()),
            _ => None,
        }
    }

    /// A statement keyword: upper-case letters, digits and `_`.
    fn keyword(&mut self) -> Option<&'a str> {
        self.ws();
        let from = self.i;
        while self
            .peek()
            .is_some_and(|b| b.is_ascii_uppercase() || b.is_ascii_digit() || b == b'_')
        {
            self.i += 1;
        }
        (self.i > from).then_some(())?;
        self.text(from)
    }

    fn peek_keyword(&mut self) -> Option<&'a str> {
        let save = self.i;
        let k = self.keyword();
        self.i = save;
        k
    }

    /// `ident`: a letter or `_`, then letters, digits and `_`.
    fn ident(&mut self) -> Option<&'a str> {
        self.ws();
        if !self
            .peek()
            .is_some_and(|b| b.is_ascii_alphabetic() || b == b'_')
        {
            return None;
        }
        self.ident_ext()
    }

    /// `ident_ext`: letters, digits and `_` (also the multiplexer indicator's lexeme).
    fn ident_ext(&mut self) -> Option<&'a str> {
        self.ws();
        let from = self.i;
        while self
            .peek()
            .is_some_and(|b| b.is_ascii_alphanumeric() || b == b'_')
        {
            self.i += 1;
        }
        (self.i > from).then_some(())?;
        self.text(from)
    }

    fn punct(&mut self, p: u8) -> Option<()> {
        self.ws();
        (self.byte()? == p).then_some(())
    }

    fn digits(&mut self) -> usize {
        let from = self.i;
        while self.peek().is_some_and(|b| b.is_ascii_digit()) {
            self.i += 1;
        }
        self.i - from
    }

    /// `uint` (digits) as `u64` (`can-dbc`'s `parse_uint`).
    fn uint(&mut self) -> Option<u64> {
        self.ws();
        let from = self.i;
        (self.digits() > 0).then_some(())?;
        self.text(from)?.parse().ok()
    }

    /// `int` (an optional sign, digits) as `i64`.
    fn int(&mut self) -> Option<i64> {
        self.ws();
        let from = self.i;
        if matches!(self.peek(), Some(b'+' | b'-')) {
            self.i += 1;
        }
        (self.digits() > 0).then_some(())?;
        self.text(from)?.parse().ok()
    }

    /// The text of a `number`: `[+-]? (digits ("." digits)? | "." digits) ([eE] [+-]? digits)?`.
    fn number(&mut self) -> Option<&'a str> {
        self.ws();
        let from = self.i;
        if matches!(self.peek(), Some(b'+' | b'-')) {
            self.i += 1;
        }
        if self.digits() > 0 {
            if self.peek() == Some(b'.') && self.s.get(self.i + 1).is_some_and(u8::is_ascii_digit) {
                self.i += 1;
                self.digits();
            }
        } else {
            (self.peek() == Some(b'.')).then_some(())?;
            self.i += 1;
            (self.digits() > 0).then_some(())?;
        }
        if matches!(self.peek(), Some(b'e' | b'E')) {
            let save = self.i;
            self.i += 1;
            if matches!(self.peek(), Some(b'+' | b'-')) {
                self.i += 1;
            }
            if self.digits() == 0 {
                self.i = save;
            }
        }
        self.text(from)
    }

    /// The content of a `quoted_str`, as `can-dbc` keeps it: everything between the quotes,
    /// with `\"` left as it is (it does not end the string).
    fn quoted(&mut self) -> Option<&'a str> {
        self.ws();
        (self.byte()? == b'"').then_some(())?;
        let from = self.i;
        loop {
            match self.byte()? {
                b'"' => break,
                b'\\' if self.peek() == Some(b'"') => self.i += 1,
                _ => {}
            }
        }
        std::str::from_utf8(self.s.get(from..self.i - 1)?).ok()
    }

    /// The rest of the line.
    fn skip_line(&mut self) {
        while self.peek().is_some_and(|b| b != b'\n' && b != b'\r') {
            self.i += 1;
        }
    }

    /// A statement that may continue on indented lines (`NS_`, `BU_`): its line and every
    /// following line that starts with a space or a tab, or is empty.
    fn skip_block(&mut self) -> Option<()> {
        self.skip_line();
        loop {
            let save = self.i;
            if !self.newline_raw() {
                return Some(());
            }
            match self.peek() {
                Some(b' ' | b'\t') => self.skip_line(),
                Some(b'\n' | b'\r') => {}
                _ => {
                    self.i = save;
                    return Some(());
                }
            }
        }
    }

    /// One `NEWLINE`, without whitespace before it.
    fn newline_raw(&mut self) -> bool {
        match self.peek() {
            Some(b'\n') => {
                self.i += 1;
                true
            }
            Some(b'\r') => {
                self.i += 1;
                if self.peek() == Some(b'\n') {
                    self.i += 1;
                }
                true
            }
            _ => false,
        }
    }

    /// Up to and including the statement's `;`, over quoted strings (which may hold `;` and
    /// newlines); the statement must end on that line.
    fn skip_statement(&mut self) -> Option<()> {
        loop {
            match self.peek()? {
                b'"' => {
                    self.quoted()?;
                }
                b';' => {
                    self.i += 1;
                    return self.end_of_line();
                }
                b'\n' | b'\r' => return None,
                _ => self.i += 1,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::{Path, PathBuf};

    /// The fields of a parse that `load` reads.
    type Used = (
        Vec<Message>,
        Vec<Comment>,
        Vec<ValueDescription>,
        Vec<SignalExtendedValueTypeList>,
        Vec<ExtendedMultiplex>,
    );

    fn used(d: can_dbc::Dbc) -> Used {
        (
            d.messages,
            d.comments,
            d.value_descriptions,
            d.signal_extended_value_type_list,
            d.extended_multiplex,
        )
    }

    fn dbc_files(dir: &Path, out: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                if !p.ends_with("target") && !p.ends_with(".git") {
                    dbc_files(&p, out);
                }
            } else if p.extension().is_some_and(|x| x == "dbc") {
                out.push(p);
            }
        }
    }

    fn text_of(p: &Path) -> String {
        let bytes = std::fs::read(p).unwrap();
        match String::from_utf8(bytes.clone()) {
            Ok(t) => t,
            Err(_) => can_dbc::decode_cp1252(&bytes).unwrap().into_owned(),
        }
    }

    /// Every DBC file of the repository (opendbc's, canav's own, the tests') and of
    /// `../shared/fixtures` when present: the reader takes each one `can-dbc` takes, with
    /// the same messages, signals, comments, value descriptions and value types.
    #[test]
    fn agrees_with_can_dbc_on_every_dbc_file() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let mut files = Vec::new();
        dbc_files(root, &mut files);
        dbc_files(&root.join("../shared/fixtures"), &mut files);
        files.sort();
        let mut compared = 0;
        for p in &files {
            let text = text_of(p);
            let Ok(reference) = can_dbc::Dbc::try_from(text.as_str()) else {
                continue;
            };
            let fast = read(&text).unwrap_or_else(|| panic!("{}: not read", p.display()));
            assert!(used(fast) == used(reference), "{}: differs", p.display());
            compared += 1;
        }
        eprintln!("{compared} of {} files", files.len());
        assert!(compared >= 20, "only {compared} DBC files compared");
    }

    const SMALL: &str = include_str!("../../tests/data/opendbc/toyota_adas.dbc");

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(300))]

        /// On mutated DBC text (bytes deleted, replaced or inserted; spaces and tabs between
        /// tokens, CRLF, `//` comments, odd numbers), whenever both read the text they read
        /// the same, and the reader never panics.
        #[test]
        fn agrees_with_can_dbc_on_mutated_text(
            edits in proptest::collection::vec(
                (0usize..100_000, proptest::prop_oneof![
                    proptest::strategy::Just(String::new()),
                    proptest::strategy::Just(" ".to_string()),
                    proptest::strategy::Just("\t".to_string()),
                    proptest::strategy::Just("\r\n".to_string()),
                    proptest::strategy::Just("\n".to_string()),
                    proptest::strategy::Just(" // note\n".to_string()),
                    proptest::strategy::Just("1E-05".to_string()),
                    proptest::strategy::Just(".5".to_string()),
                    proptest::strategy::Just("\\\"".to_string()),
                    "[ -~]{1,3}",
                ], 0usize..3),
                1..4,
            ),
        ) {
            let mut text = SMALL.to_string();
            for (at, ins, del) in edits {
                let mut at = at % text.len();
                while !text.is_char_boundary(at) {
                    at -= 1;
                }
                // Blanks go next to a space (between two tokens, where the grammar allows
                // them), so that many mutated texts still parse and are compared.
                if ins.trim().is_empty() && ins != "\r\n" && ins != "\n" {
                    at = text[at..].find(' ').map_or(at, |k| at + k);
                }
                let del = if ins.trim().is_empty() { 0 } else { del };
                let mut end = (at + del).min(text.len());
                while !text.is_char_boundary(end) {
                    end += 1;
                }
                text.replace_range(at..end, &ins);
            }
            let fast = read(&text);
            if let (Some(fast), Ok(reference)) = (fast, can_dbc::Dbc::try_from(text.as_str())) {
                proptest::prop_assert!(used(fast) == used(reference), "{:?}", text);
            }
        }
    }
}
