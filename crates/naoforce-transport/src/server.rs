//! The qi server side and the replay server. Owned by the Transport II work.
