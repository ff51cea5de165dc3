//! Service configuration (`canav.toml`).
