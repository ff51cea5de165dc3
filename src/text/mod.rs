//! Line-oriented text output without `format!` machinery on the hot path: numbers appended
//! straight into a byte buffer ([`num`]), and the JSONL/CSV lines of `canav dbc decode`
//! ([`decoded`]). Every function here writes exactly the text the `std::fmt` expression named
//! in its doc would, so switching to it changes no output byte; the tests check that against
//! `std::fmt` itself.

pub mod decoded;
pub mod fixed;
pub mod num;
pub mod row_buf;
