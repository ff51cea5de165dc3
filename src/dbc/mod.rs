//! DBC files: loading (via `can-dbc`) and per-message compiled decode/encode plans.
