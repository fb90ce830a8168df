//! naoforce observer crate.
