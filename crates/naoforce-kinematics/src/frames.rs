//! Frame-tagged points and poses.
//!
//! A [`Point<F>`] is a position in metres expressed in frame `F`. A [`Pose<A, B>`] is
//! "frame A in frame B": it maps A-coordinates to B-coordinates, `p_B = R · p_A + t`,
//! where `t` is the origin of A in B and the columns of `R` are A's axes in B. The frame
//! markers are zero-sized types, so a `Point<Torso>` cannot be passed where a
//! `Point<LeftSole>` is expected, and poses compose only when the frames match.

use nalgebra::{Matrix3, Vector3};
use std::fmt;
use std::marker::PhantomData;

/// The NAOqi torso frame (`FRAME_TORSO`): x forward, y left, z up in the zero posture.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Torso;
/// The left sole frame (`l_sole`): under the left ankle, in the sole plane, axes of the foot.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LeftSole;
/// The right sole frame (`r_sole`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RightSole;

fn frame_name<F>() -> &'static str {
    let full = std::any::type_name::<F>();
    full.rsplit("::").next().unwrap_or(full)
}

/// A point in frame `F`, metres.
pub struct Point<F> {
    coords: Vector3<f64>,
    frame: PhantomData<fn() -> F>,
}

impl<F> Point<F> {
    /// The point (x, y, z) in frame `F`, metres.
    pub fn new(x: f64, y: f64, z: f64) -> Self {
        Self::from_coords(Vector3::new(x, y, z))
    }

    /// The point with these coordinates in frame `F`, metres.
    pub fn from_coords(coords: Vector3<f64>) -> Self {
        Self {
            coords,
            frame: PhantomData,
        }
    }

    /// Coordinates in frame `F`, metres.
    pub fn coords_m(&self) -> Vector3<f64> {
        self.coords
    }

    /// x coordinate, metres.
    pub fn x(&self) -> f64 {
        self.coords.x
    }

    /// y coordinate, metres.
    pub fn y(&self) -> f64 {
        self.coords.y
    }

    /// z coordinate, metres.
    pub fn z(&self) -> f64 {
        self.coords.z
    }

    /// `[x, y, z]`, metres.
    pub fn to_array(&self) -> [f64; 3] {
        [self.coords.x, self.coords.y, self.coords.z]
    }
}

impl<F> Clone for Point<F> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<F> Copy for Point<F> {}
impl<F> PartialEq for Point<F> {
    fn eq(&self, other: &Self) -> bool {
        self.coords == other.coords
    }
}
impl<F> fmt::Debug for Point<F> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "Point<{}>({}, {}, {})",
            frame_name::<F>(),
            self.coords.x,
            self.coords.y,
            self.coords.z
        )
    }
}

/// Frame `A` expressed in frame `B`: maps A-coordinates to B-coordinates.
pub struct Pose<A, B> {
    rotation: Matrix3<f64>,
    translation: Vector3<f64>,
    frames: PhantomData<fn() -> (A, B)>,
}

impl<A, B> Pose<A, B> {
    /// From a rotation (columns: A's axes in B; must be orthonormal, not checked) and a
    /// translation (A's origin in B, metres).
    pub fn from_parts(rotation: Matrix3<f64>, translation: Vector3<f64>) -> Self {
        Self {
            rotation,
            translation,
            frames: PhantomData,
        }
    }

    /// The identity: A and B coincide.
    pub fn identity() -> Self {
        Self::from_parts(Matrix3::identity(), Vector3::zeros())
    }

    /// Origin of A in B, metres.
    pub fn translation_m(&self) -> Vector3<f64> {
        self.translation
    }

    /// Rotation from A to B (columns: A's axes in B).
    pub fn rotation(&self) -> Matrix3<f64> {
        self.rotation
    }

    /// B in A.
    pub fn inverse(&self) -> Pose<B, A> {
        let rt = self.rotation.transpose();
        Pose::from_parts(rt, -(rt * self.translation))
    }

    /// The point `p` (given in A) in B.
    pub fn transform_point(&self, p: &Point<A>) -> Point<B> {
        Point::from_coords(self.rotation * p.coords + self.translation)
    }

    /// Composition: `self` (A in B) followed by `outer` (B in C) gives A in C.
    pub fn then<C>(&self, outer: &Pose<B, C>) -> Pose<A, C> {
        Pose::from_parts(
            outer.rotation * self.rotation,
            outer.rotation * self.translation + outer.translation,
        )
    }

    /// The rotation as URDF roll, pitch, yaw (fixed axes, `R = Rz(yaw)·Ry(pitch)·Rx(roll)`),
    /// radians.
    pub fn rpy(&self) -> [f64; 3] {
        let r = &self.rotation;
        let pitch = (-r[(2, 0)]).atan2((r[(0, 0)] * r[(0, 0)] + r[(1, 0)] * r[(1, 0)]).sqrt());
        if pitch.cos().abs() < 1e-12 {
            // Gimbal lock: put the whole rotation about z into yaw.
            let yaw = (-r[(0, 1)]).atan2(r[(1, 1)]);
            [0.0, pitch, yaw]
        } else {
            [
                r[(2, 1)].atan2(r[(2, 2)]),
                pitch,
                r[(1, 0)].atan2(r[(0, 0)]),
            ]
        }
    }

    /// The rotation as rows, `[[r00, r01, r02], [r10, …], [r20, …]]`.
    pub fn rotation_rows(&self) -> [[f64; 3]; 3] {
        let r = &self.rotation;
        [
            [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
            [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
            [r[(2, 0)], r[(2, 1)], r[(2, 2)]],
        ]
    }
}

impl<A, B> Clone for Pose<A, B> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<A, B> Copy for Pose<A, B> {}
impl<A, B> PartialEq for Pose<A, B> {
    fn eq(&self, other: &Self) -> bool {
        self.rotation == other.rotation && self.translation == other.translation
    }
}
impl<A, B> fmt::Debug for Pose<A, B> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct(&format!(
            "Pose<{} in {}>",
            frame_name::<A>(),
            frame_name::<B>()
        ))
        .field("translation_m", &self.translation.as_slice())
        .field("rotation_rows", &self.rotation_rows())
        .finish()
    }
}

/// Rotation matrix from URDF roll, pitch, yaw (fixed axes): `Rz(yaw)·Ry(pitch)·Rx(roll)`.
pub fn rotation_from_rpy(roll: f64, pitch: f64, yaw: f64) -> Matrix3<f64> {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    Matrix3::new(
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rpy_round_trip() {
        let r = rotation_from_rpy(0.1, -0.3, 0.7);
        let p: Pose<Torso, LeftSole> = Pose::from_parts(r, Vector3::new(1.0, 2.0, 3.0));
        let [roll, pitch, yaw] = p.rpy();
        assert!((roll - 0.1).abs() < 1e-12);
        assert!((pitch + 0.3).abs() < 1e-12);
        assert!((yaw - 0.7).abs() < 1e-12);
    }

    #[test]
    fn inverse_then_is_identity() {
        let p: Pose<Torso, LeftSole> = Pose::from_parts(
            rotation_from_rpy(0.4, 0.2, -1.0),
            Vector3::new(0.1, -0.2, 0.3),
        );
        let id = p.then(&p.inverse());
        assert!((id.rotation() - Matrix3::identity()).norm() < 1e-12);
        assert!(id.translation_m().norm() < 1e-12);
        let q = Point::<Torso>::new(0.3, 0.2, 0.1);
        let back = p.inverse().transform_point(&p.transform_point(&q));
        assert!((back.coords_m() - q.coords_m()).norm() < 1e-12);
    }

    #[test]
    fn debug_names_frames() {
        let p = Point::<Torso>::new(1.0, 0.0, 0.0);
        assert_eq!(format!("{p:?}"), "Point<Torso>(1, 0, 0)");
        let pose: Pose<LeftSole, Torso> = Pose::identity();
        assert!(format!("{pose:?}").starts_with("Pose<LeftSole in Torso>"));
    }
}
