//! Vehicle profiles: which DBC signals become which navigation measurements.
