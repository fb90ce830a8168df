//! naoforce configuration: TOML, layered, strict. Owned by the observer work.
#![allow(dead_code)]
