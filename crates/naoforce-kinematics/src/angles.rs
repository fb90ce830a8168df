//! Joint angles, indexed like [`crate::RobotModel::joint_names`].

/// One value per independent joint of a model (radians, or metres for prismatic joints),
/// in the order of [`crate::RobotModel::joint_names`]. Build it with
/// [`crate::RobotModel::zero_angles`] or [`crate::RobotModel::angles_from_named`] and
/// update it in place every tick with [`JointAngles::set`].
#[derive(Clone, Debug, PartialEq)]
pub struct JointAngles {
    values: Vec<f64>,
}

impl JointAngles {
    /// `len` zeros.
    pub fn zeros(len: usize) -> Self {
        Self {
            values: vec![0.0; len],
        }
    }

    /// From a vector in the model's joint order.
    pub fn from_vec(values: Vec<f64>) -> Self {
        Self { values }
    }

    /// Sets joint `index`. An index past the end is ignored (see [`Self::try_set`] for a
    /// checked version).
    pub fn set(&mut self, index: usize, rad: f64) {
        if let Some(v) = self.values.get_mut(index) {
            *v = rad;
        }
    }

    /// Sets joint `index`; returns `false` (and changes nothing) if `index` is past the end.
    pub fn try_set(&mut self, index: usize, rad: f64) -> bool {
        match self.values.get_mut(index) {
            Some(v) => {
                *v = rad;
                true
            }
            None => false,
        }
    }

    /// The value of joint `index`; NaN for an index past the end (so that a wrong index
    /// shows up in every result instead of silently reading 0).
    pub fn get(&self, index: usize) -> f64 {
        self.values.get(index).copied().unwrap_or(f64::NAN)
    }

    /// Number of joints.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// `true` for a model without movable joints.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// All values in model order.
    pub fn as_slice(&self) -> &[f64] {
        &self.values
    }

    /// All values in model order, mutable.
    pub fn as_mut_slice(&mut self) -> &mut [f64] {
        &mut self.values
    }
}
