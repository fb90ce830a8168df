//! ALMemory key layout shared by `estimate`, `record` and `run`: the ordered list of keys the
//! observer needs for one [`Sample`], and the conversion of one row of values into a sample.

use naoforce_kinematics::{JointAngles, RobotModel};

use crate::config::{FSR_CELL_NAMES, FSR_CELLS};
use crate::observer::Sample;

/// The DCM clock (ms, integer); optional — read with the sample when available.
pub const DCM_TIME_KEY: &str = "DCM/Time";

/// Prefix of all device keys.
pub const DEVICE_PREFIX: &str = "Device/SubDeviceList/";

/// Accelerometer keys (x, y, z), raw NAOqi signs.
pub const ACCELEROMETER_KEYS: [&str; 3] = [
    "Device/SubDeviceList/InertialSensor/AccelerometerX/Sensor/Value",
    "Device/SubDeviceList/InertialSensor/AccelerometerY/Sensor/Value",
    "Device/SubDeviceList/InertialSensor/AccelerometerZ/Sensor/Value",
];

/// Gyroscope keys (x, y, z).
pub const GYROSCOPE_KEYS: [&str; 3] = [
    "Device/SubDeviceList/InertialSensor/GyroscopeX/Sensor/Value",
    "Device/SubDeviceList/InertialSensor/GyroscopeY/Sensor/Value",
    "Device/SubDeviceList/InertialSensor/GyroscopeZ/Sensor/Value",
];

/// Torso angle keys (x = roll, y = pitch, z = yaw, drifting).
pub const ANGLE_KEYS: [&str; 3] = [
    "Device/SubDeviceList/InertialSensor/AngleX/Sensor/Value",
    "Device/SubDeviceList/InertialSensor/AngleY/Sensor/Value",
    "Device/SubDeviceList/InertialSensor/AngleZ/Sensor/Value",
];

/// The ALMemory key of FSR cell `i` (in [`FSR_CELL_NAMES`] order).
pub fn fsr_key(i: usize) -> Option<String> {
    FSR_CELL_NAMES
        .get(i)
        .map(|n| format!("{DEVICE_PREFIX}{n}/Sensor/Value"))
}

/// The ALMemory key of a joint's measured position.
pub fn joint_position_key(joint: &str) -> String {
    format!("{DEVICE_PREFIX}{joint}/Position/Sensor/Value")
}

/// A required input was missing (or not a number).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("missing required input `{key}`")]
pub struct MissingInput {
    /// The ALMemory key.
    pub key: String,
}

/// Index of the first FSR key in [`InputLayout::keys`].
pub const FSR_OFFSET: usize = 0;
/// Index of AccelerometerX.
pub const ACCELEROMETER_OFFSET: usize = FSR_CELLS;
/// Index of GyroscopeX.
pub const GYROSCOPE_OFFSET: usize = ACCELEROMETER_OFFSET + 3;
/// Index of AngleX.
pub const ANGLE_OFFSET: usize = GYROSCOPE_OFFSET + 3;
/// Index of the first joint key.
pub const JOINT_OFFSET: usize = ANGLE_OFFSET + 3;

/// Ordered ALMemory keys of one observer sample: the 8 FSR cells, accelerometer X/Y/Z,
/// gyroscope X/Y/Z, AngleX/Y/Z, then the model's joints in [`RobotModel::joint_names`] order.
/// `DCM/Time` is not part of it (optional, see [`DCM_TIME_KEY`]).
#[derive(Debug, Clone, PartialEq)]
pub struct InputLayout {
    keys: Vec<String>,
    joints: usize,
}

impl InputLayout {
    /// Layout for `model`'s joints.
    pub fn new(model: &RobotModel) -> Self {
        Self::from_joint_names(model.joint_names())
    }

    /// Layout for an explicit joint list.
    pub fn from_joint_names(joint_names: &[String]) -> Self {
        let mut keys = Vec::with_capacity(JOINT_OFFSET + joint_names.len());
        keys.extend((0..FSR_CELLS).filter_map(fsr_key));
        keys.extend(ACCELEROMETER_KEYS.iter().map(|k| k.to_string()));
        keys.extend(GYROSCOPE_KEYS.iter().map(|k| k.to_string()));
        keys.extend(ANGLE_KEYS.iter().map(|k| k.to_string()));
        keys.extend(joint_names.iter().map(|j| joint_position_key(j)));
        Self {
            keys,
            joints: joint_names.len(),
        }
    }

    /// The ordered key list.
    pub fn keys(&self) -> &[String] {
        &self.keys
    }

    /// Number of joint keys at the end.
    pub fn joint_count(&self) -> usize {
        self.joints
    }

    /// For each layout key, its index in `available` (e.g. a recording's columns); the first
    /// layout key not in `available` is the error. AngleZ is optional (it drifts and is not
    /// used): when absent its index is `None`.
    pub fn column_map(&self, available: &[String]) -> Result<Vec<Option<usize>>, MissingInput> {
        self.keys
            .iter()
            .enumerate()
            .map(|(i, k)| match available.iter().position(|a| a == k) {
                Some(p) => Ok(Some(p)),
                None if i == ANGLE_OFFSET + 2 => Ok(None),
                None => Err(MissingInput { key: k.clone() }),
            })
            .collect()
    }

    /// Build a sample from `values` in [`InputLayout::keys`] order. `joints` (sized for the
    /// model, e.g. from [`RobotModel::zero_angles`]) is filled in place and copied into the
    /// sample. A missing or non-finite value is an error naming its key (AngleZ may be missing:
    /// it is not used). For an allocation-free loop use [`InputLayout::fill_sample`].
    pub fn sample(
        &self,
        time_s: f64,
        values: &[Option<f64>],
        joints: &mut JointAngles,
    ) -> Result<Sample, MissingInput> {
        let mut out = Sample {
            time_s,
            fsr_kg: [0.0; FSR_CELLS],
            accelerometer: [0.0; 3],
            gyroscope: [0.0; 3],
            angle_rad: [0.0; 3],
            joints: JointAngles::zeros(0),
        };
        self.sample_into(time_s, values, joints, &mut out)?;
        out.joints = joints.clone();
        Ok(out)
    }

    /// Like [`InputLayout::sample`] but overwrites an existing sample (no allocation).
    pub fn fill_sample(
        &self,
        time_s: f64,
        values: &[Option<f64>],
        sample: &mut Sample,
    ) -> Result<(), MissingInput> {
        let mut joints = std::mem::replace(&mut sample.joints, JointAngles::zeros(0));
        let r = self.sample_into(time_s, values, &mut joints, sample);
        sample.joints = joints;
        r
    }

    fn sample_into(
        &self,
        time_s: f64,
        values: &[Option<f64>],
        joints: &mut JointAngles,
        out: &mut Sample,
    ) -> Result<(), MissingInput> {
        let get = |i: usize| -> Result<f64, MissingInput> {
            match values.get(i).copied().flatten() {
                Some(v) if v.is_finite() => Ok(v),
                _ => Err(MissingInput {
                    key: self.keys.get(i).cloned().unwrap_or_default(),
                }),
            }
        };
        for i in 0..FSR_CELLS {
            out.fsr_kg[i] = get(FSR_OFFSET + i)?;
        }
        for i in 0..3 {
            out.accelerometer[i] = get(ACCELEROMETER_OFFSET + i)?;
            out.gyroscope[i] = get(GYROSCOPE_OFFSET + i)?;
        }
        out.angle_rad[0] = get(ANGLE_OFFSET)?;
        out.angle_rad[1] = get(ANGLE_OFFSET + 1)?;
        out.angle_rad[2] = get(ANGLE_OFFSET + 2).unwrap_or(0.0);
        if joints.len() < self.joints {
            return Err(MissingInput {
                key: self
                    .keys
                    .get(JOINT_OFFSET + joints.len())
                    .cloned()
                    .unwrap_or_default(),
            });
        }
        for j in 0..self.joints {
            joints.set(j, get(JOINT_OFFSET + j)?);
        }
        out.time_s = time_s;
        Ok(())
    }
}
