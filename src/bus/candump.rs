//! candump `-L` text format reader and writer.
