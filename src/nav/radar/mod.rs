//! ACC radar aiding (spec §5, issue 9).

pub mod thesis;
