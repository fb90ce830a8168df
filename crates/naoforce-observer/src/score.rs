//! Scoring of estimates against truth (owned by the observer-tooling work).
