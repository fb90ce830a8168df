//! Synthetic LIPM scenario generator (owned by the observer-tooling work).
