//! Dataset writer.
