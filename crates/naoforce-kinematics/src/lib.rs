//! naoforce kinematics crate.
