//! Kalman filter on the linear inverted pendulum with a ZMP-offset (force) state, per axis
//! (in the spirit of Stephens 2011 and SEROW's CoM EKF, reduced to what an FSR-only NAO has).
//!
//! State `x = [c, ċ, d]`: CoM position and velocity (ground axes, relative to the support
//! sole) and the ZMP offset `d = F·h/(M·g)` the external force causes. Model, with the measured
//! CoP `p` as input and `ω² = g/Z_c`:
//!
//! ```text
//! ċ = v,   v̇ = ω²·(c − p + d) + w_v,   ḋ = w_d
//! ```
//!
//! Measurements: the kinematic CoM `c_kin = c + n_c` and the IMU acceleration turned into
//! `a + ω²·p = ω²·(c + d) + n_a`. In a static stance this reduces to `d = p − c`, without the
//! accelerometer's noise that the paper's `p − (c − Z_c·ẍ/g)` carries; while moving, the
//! accelerometer keeps the CoM acceleration (hence `d`) right.

/// Noise parameters of one step (standard deviations; `_sqrt_s` = per √s intensity).
#[derive(Debug, Clone, Copy)]
pub struct LipmNoise {
    /// Kinematic CoM measurement noise, m.
    pub com_m: f64,
    /// IMU horizontal acceleration noise, m/s².
    pub acc_m_s2: f64,
    /// Measured CoP noise (enters through the input), m.
    pub zmp_m: f64,
    /// Unmodelled CoM acceleration (multi-body effects), m/s² per √s.
    pub unmodelled_acc_m_s2_sqrt_s: f64,
    /// Random walk of the ZMP offset, m per √s.
    pub offset_m_sqrt_s: f64,
}

type M3 = [[f64; 3]; 3];

fn mat_mul(a: &M3, b: &M3) -> M3 {
    let mut r = [[0.0; 3]; 3];
    for (i, row) in r.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    r
}

fn transpose(a: &M3) -> M3 {
    let mut r = [[0.0; 3]; 3];
    for (i, row) in r.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = a[j][i];
        }
    }
    r
}

/// One axis of the LIPM Kalman filter.
#[derive(Debug, Clone, Copy, Default)]
pub struct LipmKalmanAxis {
    x: [f64; 3],
    p: M3,
    initialised: bool,
}

impl LipmKalmanAxis {
    /// Estimated ZMP offset `d`, m.
    pub fn offset_m(&self) -> f64 {
        self.x[2]
    }

    /// Estimated CoM position, m.
    pub fn com_m(&self) -> f64 {
        self.x[0]
    }

    /// Variance of the offset estimate, m².
    pub fn offset_variance(&self) -> f64 {
        self.p[2][2]
    }

    /// Move the position origin by `delta` (support-foot change): `c ← c + delta`.
    pub fn shift_position(&mut self, delta_m: f64) {
        self.x[0] += delta_m;
    }

    /// Forget the state.
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// One predict/update cycle. `omega2 = g/Z_c`; `zmp_m`, `com_m` are the measured CoP and
    /// kinematic CoM (same frame), `acc_m_s2` the IMU horizontal acceleration. Returns `d`.
    pub fn step(
        &mut self,
        dt: f64,
        omega2: f64,
        zmp_m: f64,
        com_m: f64,
        acc_m_s2: f64,
        noise: &LipmNoise,
    ) -> f64 {
        if !self.initialised {
            self.x = [com_m, 0.0, zmp_m - com_m + acc_m_s2 / omega2];
            let sd = noise.acc_m_s2 / omega2;
            self.p = [
                [noise.com_m * noise.com_m, 0.0, 0.0],
                [0.0, 0.01, 0.0],
                [0.0, 0.0, sd * sd + noise.zmp_m * noise.zmp_m],
            ];
            self.initialised = true;
            return self.x[2];
        }
        let w = omega2.sqrt();
        let (sh, ch) = ((w * dt).sinh(), (w * dt).cosh());
        // Exact LIPM transition with the input (d − p) held over the step.
        let a: M3 = [
            [ch, sh / w, ch - 1.0],
            [w * sh, ch, w * sh],
            [0.0, 0.0, 1.0],
        ];
        let b = [-(ch - 1.0), -w * sh, 0.0];
        let x = self.x;
        let mut xp = [0.0; 3];
        for (i, v) in xp.iter_mut().enumerate() {
            *v = a[i][0] * x[0] + a[i][1] * x[1] + a[i][2] * x[2] + b[i] * zmp_m;
        }
        // Process noise: unmodelled acceleration (white in v̇), CoP noise through the input,
        // offset random walk.
        let qa = noise.unmodelled_acc_m_s2_sqrt_s.powi(2);
        let qd = noise.offset_m_sqrt_s.powi(2) * dt;
        let sp2 = noise.zmp_m * noise.zmp_m;
        let mut q: M3 = [
            [qa * dt.powi(3) / 3.0, qa * dt * dt / 2.0, 0.0],
            [qa * dt * dt / 2.0, qa * dt, 0.0],
            [0.0, 0.0, qd],
        ];
        for (i, row) in q.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v += b[i] * b[j] * sp2;
            }
        }
        let ap = mat_mul(&a, &self.p);
        let mut pp = mat_mul(&ap, &transpose(&a));
        for (i, row) in pp.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v += q[i][j];
            }
        }
        self.x = xp;
        self.p = pp;
        // Sequential scalar updates.
        self.update([1.0, 0.0, 0.0], com_m, noise.com_m * noise.com_m);
        let ra = noise.acc_m_s2 * noise.acc_m_s2 + omega2 * omega2 * sp2;
        self.update([omega2, 0.0, omega2], acc_m_s2 + omega2 * zmp_m, ra);
        if !self.x.iter().all(|v| v.is_finite()) {
            self.reset();
            return 0.0;
        }
        self.x[2]
    }

    fn update(&mut self, h: [f64; 3], z: f64, r: f64) {
        let ph = [
            self.p[0][0] * h[0] + self.p[0][1] * h[1] + self.p[0][2] * h[2],
            self.p[1][0] * h[0] + self.p[1][1] * h[1] + self.p[1][2] * h[2],
            self.p[2][0] * h[0] + self.p[2][1] * h[1] + self.p[2][2] * h[2],
        ];
        let s = h[0] * ph[0] + h[1] * ph[1] + h[2] * ph[2] + r;
        if !(s.is_finite() && s > 0.0) {
            return;
        }
        let k = [ph[0] / s, ph[1] / s, ph[2] / s];
        let innov = z - (h[0] * self.x[0] + h[1] * self.x[1] + h[2] * self.x[2]);
        for (xi, ki) in self.x.iter_mut().zip(k) {
            *xi += ki * innov;
        }
        let p = self.p;
        for i in 0..3 {
            for j in 0..3 {
                self.p[i][j] = p[i][j] - k[i] * ph[j];
            }
        }
        // Keep P symmetric.
        for i in 0..3 {
            for j in (i + 1)..3 {
                let m = 0.5 * (self.p[i][j] + self.p[j][i]);
                self.p[i][j] = m;
                self.p[j][i] = m;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise() -> LipmNoise {
        LipmNoise {
            com_m: 0.0005,
            acc_m_s2: 0.05,
            zmp_m: 0.001,
            unmodelled_acc_m_s2_sqrt_s: 0.5,
            offset_m_sqrt_s: 0.02,
        }
    }

    #[test]
    fn static_stance_gives_cop_minus_com() {
        let mut k = LipmKalmanAxis::default();
        let omega2 = 9.81 / 0.26;
        let mut d = 0.0;
        for _ in 0..600 {
            d = k.step(1.0 / 60.0, omega2, 0.012, 0.020, 0.0, &noise());
        }
        assert!((d - (-0.008)).abs() < 1e-4, "{d}");
    }

    #[test]
    fn tracks_a_step_in_the_offset() {
        let mut k = LipmKalmanAxis::default();
        let omega2 = 9.81 / 0.26;
        for _ in 0..120 {
            k.step(1.0 / 60.0, omega2, 0.02, 0.02, 0.0, &noise());
        }
        // The CoP jumps 10 mm back (external push), the CoM stays: offset −10 mm.
        let mut d = 0.0;
        for _ in 0..30 {
            d = k.step(1.0 / 60.0, omega2, 0.01, 0.02, 0.0, &noise());
        }
        assert!((d + 0.01).abs() < 0.002, "{d}");
        assert!(k.offset_variance() > 0.0);
    }

    #[test]
    fn pendulum_motion_without_force_gives_no_offset() {
        // c = A sin(ωt) around the CoP of a LIPM: p = c − c̈/ω² (no force).
        let mut k = LipmKalmanAxis::default();
        let omega2 = 9.81 / 0.26;
        let f = 2.0 * std::f64::consts::PI;
        let mut worst: f64 = 0.0;
        for i in 0..600 {
            let t = i as f64 / 60.0;
            let c = 0.02 * (f * t).sin();
            let acc = -f * f * c;
            let p = c - acc / omega2;
            let d = k.step(1.0 / 60.0, omega2, p, c, acc, &noise());
            if i > 60 {
                worst = worst.max(d.abs());
            }
        }
        assert!(worst < 5e-4, "{worst}");
    }
}
