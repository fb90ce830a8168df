//! The recording format (docs/recording-format.md). Owned by the observer work.
