//! The daemon loop behind `naoforce run` and `naoforce demo`: tick schedule, sinks, health. Owned by the daemon work.
#![allow(dead_code)]
