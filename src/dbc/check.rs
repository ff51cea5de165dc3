//! Lints of a loaded DBC for `canav dbc check`: things that load but are probably wrong.
