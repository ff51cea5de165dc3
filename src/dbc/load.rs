//! Turning a DBC file into a [`Dbc`]: parsing (with [`super::fast_read`], or `can-dbc` for any
//! file that reader does not take), resolving `SIG_VALTYPE_`, `VAL_`
//! and comments per signal, compiling every signal's bit layout, and indexing messages by id.

use std::collections::HashMap;
use std::path::Path;

use can_dbc::{MessageId, MultiplexIndicator, NumericValue, SignalExtendedValueType};

use super::error::DbcError;
use super::message::Message;
use super::signal::{BitLayout, ByteOrder, MuxRole, Signal, ValueKind};

/// Bit 31 of a DBC message id marks a 29-bit (extended) identifier.
const DBC_EXTENDED_FLAG: u64 = 0x8000_0000;
const STD_ID_COUNT: usize = 0x800;
const NO_MESSAGE: u32 = u32::MAX;

/// A loaded DBC database.
#[derive(Debug, Clone)]
pub struct Dbc {
    messages: Vec<Message>,
    /// Direct table for 11-bit ids: index into `messages`, or `NO_MESSAGE`.
    std_index: Vec<u32>,
    /// Extended ids, and standard ids above 0x7FF (which some DBCs declare).
    other_index: HashMap<(u32, bool), u32>,
    by_name: HashMap<String, u32>,
    warnings: Vec<String>,
}

impl Dbc {
    /// Reads and parses a DBC file (UTF-8, or Windows-1252 as Vector tools write it).
    pub fn from_file(path: &Path) -> Result<Dbc, DbcError> {
        let bytes = std::fs::read(path).map_err(|source| DbcError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        match std::str::from_utf8(&bytes) {
            Ok(text) => Self::parse(text),
            Err(_) => {
                let text = can_dbc::decode_cp1252(&bytes).ok_or_else(|| DbcError::Encoding {
                    path: path.to_path_buf(),
                })?;
                Self::parse(&text)
            }
        }
    }

    /// Parses DBC text.
    pub fn parse(text: &str) -> Result<Dbc, DbcError> {
        // can-dbc asserts some grammar invariants with `expect`; a file that trips one must be
        // a load error, not a crash of the gateway.
        let ast = match super::fast_read::read(text) {
            Some(ast) => ast,
            None => reference_parse(text)?,
        };
        let mut warnings = Vec::new();

        // can-dbc narrows standard ids to u16, so an out-of-range id such as 1075054137 would
        // silently alias another; take the ids from the text when the `BO_` lines line up.
        let text_ids = scan_message_ids(text);
        let text_ids = (text_ids.len() == ast.messages.len()).then_some(text_ids);

        let mut valtypes: HashMap<(MessageId, &str), SignalExtendedValueType> = HashMap::new();
        for v in &ast.signal_extended_value_type_list {
            valtypes.insert(
                (v.message_id, v.signal_name.as_str()),
                v.signal_extended_value_type,
            );
        }
        let mut value_names: HashMap<(MessageId, &str), &[can_dbc::ValDescription]> =
            HashMap::new();
        for vd in &ast.value_descriptions {
            if let can_dbc::ValueDescription::Signal {
                message_id,
                name,
                value_descriptions,
            } = vd
            {
                value_names.insert((*message_id, name.as_str()), value_descriptions);
            }
        }
        let mut signal_comments: HashMap<(MessageId, &str), &str> = HashMap::new();
        let mut message_comments: HashMap<MessageId, &str> = HashMap::new();
        for c in &ast.comments {
            match c {
                can_dbc::Comment::Signal {
                    message_id,
                    name,
                    comment,
                } => {
                    signal_comments.insert((*message_id, name.as_str()), comment);
                }
                can_dbc::Comment::Message { id, comment } => {
                    message_comments.insert(*id, comment);
                }
                _ => {}
            }
        }
        let extended_mux: std::collections::HashSet<MessageId> = ast
            .extended_multiplex
            .iter()
            .map(|e| e.message_id)
            .collect();

        let mut messages = Vec::with_capacity(ast.messages.len());
        for (k, m) in ast.messages.iter().enumerate() {
            // Vector's placeholder for signals not assigned to any frame.
            if m.name == "VECTOR__INDEPENDENT_SIG_MSG" {
                continue;
            }
            let raw_id = match &text_ids {
                Some(ids) => ids[k],
                None => u64::from(m.id.raw()),
            };
            let (id, extended) = if raw_id & DBC_EXTENDED_FLAG != 0 {
                ((raw_id & 0x1FFF_FFFF) as u32, true)
            } else {
                match u32::try_from(raw_id) {
                    Ok(id) => (id, false),
                    Err(_) => {
                        warnings.push(format!(
                            "message {}: id {raw_id} does not fit 32 bits; skipped",
                            m.name
                        ));
                        continue;
                    }
                }
            };
            if !extended && id > 0x7FF {
                warnings.push(format!(
                    "message {}: standard id {id:#X} is above 0x7FF and cannot appear on a bus (missing extended flag?)",
                    m.name
                ));
            }
            if extended_mux.contains(&m.id) {
                warnings.push(format!(
                    "message {}: extended multiplexing (SG_MUL_VAL_) is decoded as simple multiplexing",
                    m.name
                ));
            }
            let size = usize::try_from(m.size)
                .ok()
                .filter(|s| *s <= 64)
                .ok_or_else(|| DbcError::InvalidMessage {
                    message: m.name.clone(),
                    id,
                    reason: format!("length {} bytes exceeds 64", m.size),
                })?;

            let mut signals = Vec::with_capacity(m.signals.len());
            let mut multiplexor = None;
            for s in &m.signals {
                let invalid = |reason: String| DbcError::InvalidSignal {
                    message: m.name.clone(),
                    signal: s.name.clone(),
                    reason,
                };
                let order = match s.byte_order {
                    can_dbc::ByteOrder::LittleEndian => ByteOrder::Intel,
                    can_dbc::ByteOrder::BigEndian => ByteOrder::Motorola,
                };
                let start_bit = u32::try_from(s.start_bit)
                    .map_err(|_| invalid(format!("start bit {} out of range", s.start_bit)))?;
                let bits = u32::try_from(s.size)
                    .map_err(|_| invalid(format!("length {} out of range", s.size)))?;
                let kind = match valtypes.get(&(m.id, s.name.as_str())) {
                    Some(SignalExtendedValueType::IEEEfloat32Bit) => ValueKind::Float32,
                    Some(SignalExtendedValueType::IEEEdouble64bit) => ValueKind::Float64,
                    _ => match s.value_type {
                        can_dbc::ValueType::Signed => ValueKind::Signed,
                        can_dbc::ValueType::Unsigned => ValueKind::Unsigned,
                    },
                };
                match (kind, bits) {
                    (ValueKind::Float32, b) if b != 32 => {
                        return Err(invalid(format!("IEEE float signal has {b} bits, not 32")))
                    }
                    (ValueKind::Float64, b) if b != 64 => {
                        return Err(invalid(format!("IEEE double signal has {b} bits, not 64")))
                    }
                    _ => {}
                }
                let layout =
                    BitLayout::new(order, start_bit, bits, size).ok_or_else(|| {
                        invalid(format!(
                        "{bits} bits from start bit {start_bit} ({}) do not fit in {size} bytes",
                        if order == ByteOrder::Intel { "Intel" } else { "Motorola" }
                    ))
                    })?;
                let mux = match s.multiplexer_indicator {
                    MultiplexIndicator::Plain => MuxRole::Plain,
                    MultiplexIndicator::Multiplexor => {
                        if multiplexor.is_some() {
                            return Err(DbcError::InvalidMessage {
                                message: m.name.clone(),
                                id,
                                reason: "more than one multiplexer switch (M)".into(),
                            });
                        }
                        multiplexor = Some(signals.len());
                        MuxRole::Multiplexor
                    }
                    MultiplexIndicator::MultiplexedSignal(p) => MuxRole::Multiplexed(p),
                    // A nested switch (`m<p>M`) is only meaningful with SG_MUL_VAL_; as a
                    // simple multiplexed signal it is still decoded on its own page.
                    MultiplexIndicator::MultiplexorAndMultiplexedSignal(p) => {
                        warnings.push(format!(
                            "message {}: signal {} is a nested multiplexer (m{p}M); decoded as a plain multiplexed signal",
                            m.name, s.name
                        ));
                        MuxRole::Multiplexed(p)
                    }
                };
                let mut names: Vec<(i64, String)> = value_names
                    .get(&(m.id, s.name.as_str()))
                    .map(|v| v.iter().map(|d| (d.id, d.description.clone())).collect())
                    .unwrap_or_default();
                names.sort_by_key(|(v, _)| *v);
                names.dedup_by_key(|(v, _)| *v);
                signals.push(Signal {
                    name: s.name.clone(),
                    unit: s.unit.clone(),
                    start_bit,
                    size: bits,
                    order,
                    kind,
                    factor: s.factor,
                    offset: s.offset,
                    min: numeric(s.min),
                    max: numeric(s.max),
                    mux,
                    layout,
                    value_names: names,
                    receivers: s.receivers.clone(),
                    comment: signal_comments
                        .get(&(m.id, s.name.as_str()))
                        .map(|c| (*c).to_string()),
                });
            }
            if multiplexor.is_none()
                && signals
                    .iter()
                    .any(|s| matches!(s.mux, MuxRole::Multiplexed(_)))
            {
                return Err(DbcError::InvalidMessage {
                    message: m.name.clone(),
                    id,
                    reason: "multiplexed signals (m<page>) but no multiplexer switch (M)".into(),
                });
            }
            messages.push(Message {
                name: m.name.clone(),
                id,
                extended,
                size,
                transmitter: m.transmitter.clone(),
                comment: message_comments.get(&m.id).map(|c| (*c).to_string()),
                signals,
                multiplexor,
            });
        }

        let defined: std::collections::HashSet<(MessageId, &str)> = ast
            .messages
            .iter()
            .flat_map(|m| m.signals.iter().map(move |s| (m.id, s.name.as_str())))
            .collect();
        let mut dangling: Vec<String> = value_names
            .keys()
            .filter(|k| !defined.contains(*k))
            .map(|(id, name)| {
                format!(
                    "VAL_ {} {name}: no such signal; value table ignored",
                    id.raw()
                )
            })
            .chain(
                valtypes
                    .keys()
                    .filter(|k| !defined.contains(*k))
                    .map(|(id, name)| {
                        format!("SIG_VALTYPE_ {} {name}: no such signal; ignored", id.raw())
                    }),
            )
            .collect();
        dangling.sort();
        warnings.extend(dangling);

        let mut std_index = vec![NO_MESSAGE; STD_ID_COUNT];
        let mut other_index = HashMap::new();
        let mut by_name = HashMap::new();
        for (i, m) in messages.iter().enumerate() {
            let i = i as u32;
            let slot = if !m.extended && (m.id as usize) < STD_ID_COUNT {
                &mut std_index[m.id as usize]
            } else {
                other_index.entry((m.id, m.extended)).or_insert(NO_MESSAGE)
            };
            if *slot == NO_MESSAGE {
                *slot = i;
            } else {
                warnings.push(format!(
                    "message {}: id {:#X} already used by {}; the first definition wins",
                    m.name, m.id, messages[*slot as usize].name
                ));
            }
            if by_name.insert(m.name.clone(), i).is_some() {
                warnings.push(format!("message name {} is defined more than once", m.name));
            }
        }
        Ok(Dbc {
            messages,
            std_index,
            other_index,
            by_name,
            warnings,
        })
    }

    /// Messages in DBC order.
    pub fn messages(&self) -> &[Message] {
        &self.messages
    }

    /// The message with this identifier and frame format.
    #[inline]
    pub fn message_by_id(&self, id: u32, extended: bool) -> Option<&Message> {
        self.messages.get(self.message_index(id, extended)?)
    }

    /// Index in [`Self::messages`] of the message with this identifier and frame format.
    #[inline]
    pub fn message_index(&self, id: u32, extended: bool) -> Option<usize> {
        let i = if !extended && (id as usize) < STD_ID_COUNT {
            self.std_index[id as usize]
        } else {
            *self.other_index.get(&(id, extended))?
        };
        (i != NO_MESSAGE).then_some(i as usize)
    }

    pub fn message_by_name(&self, name: &str) -> Option<&Message> {
        self.by_name
            .get(name)
            .and_then(|&i| self.messages.get(i as usize))
    }

    /// Problems found while loading that did not prevent it (duplicate ids, unsupported
    /// constructs decoded in a simplified way, ...).
    pub fn load_warnings(&self) -> &[String] {
        &self.warnings
    }
}

/// `can-dbc`'s parse of the whole grammar: for the files [`super::fast_read`] does not read.
fn reference_parse(text: &str) -> Result<can_dbc::Dbc, DbcError> {
    std::panic::catch_unwind(|| can_dbc::Dbc::try_from(text))
        .map_err(|_| DbcError::Parse("the DBC parser failed on this input".into()))?
        .map_err(|e| DbcError::Parse(e.to_string()))
}

fn numeric(v: NumericValue) -> f64 {
    match v {
        NumericValue::Uint(u) => u as f64,
        NumericValue::Int(i) => i as f64,
        NumericValue::Double(d) => d,
    }
}

/// Message ids as written on the `BO_ <id> <name>:` lines, in file order.
fn scan_message_ids(text: &str) -> Vec<u64> {
    text.lines()
        .filter_map(|l| {
            let rest = l.trim_start().strip_prefix("BO_ ")?;
            rest.split_whitespace().next()?.parse::<u64>().ok()
        })
        .collect()
}
