//! Pinhole camera in the OpenCV convention: x right, y down, z forward,
//! `x_img ~ K (R X + t)`, pixel (0, 0)'s centre at image coordinates (0, 0).

use glam::{DMat3, DMat4, DVec3, DVec4, Mat4, Vec3};

use crate::error::InputError;

/// A calibrated camera. `k`, `r` are row-major; world units are those of the mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    pub k: [[f64; 3]; 3],
    pub r: [[f64; 3]; 3],
    pub t: [f64; 3],
    pub width: u32,
    pub height: u32,
}

/// Depth range used for a draw, in camera-frame z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthRange {
    pub near: f64,
    pub far: f64,
}

/// Tolerance on RᵀR = I: calibrations written with a few digits still pass.
const ROTATION_TOLERANCE: f64 = 1e-4;

impl Camera {
    /// Checks the numbers: finite, K upper-triangular with positive focal
    /// lengths, R a rotation, a non-empty image.
    pub fn validate(&self) -> Result<(), InputError> {
        let all = self
            .k
            .iter()
            .flatten()
            .chain(self.r.iter().flatten())
            .chain(self.t.iter());
        if all.clone().any(|v| !v.is_finite()) {
            return Err(InputError::new(
                "camera",
                "K, R and t must be finite; found NaN or infinity",
            ));
        }
        if self.width == 0 || self.height == 0 {
            return Err(InputError::new(
                "camera",
                format!(
                    "image size must be positive, got {}x{}",
                    self.width, self.height
                ),
            ));
        }
        let k = &self.k;
        if k[0][0] <= 0.0 || k[1][1] <= 0.0 {
            return Err(InputError::new(
                "camera.K",
                format!(
                    "focal lengths must be positive, got fx={} fy={}",
                    k[0][0], k[1][1]
                ),
            ));
        }
        if k[1][0] != 0.0 || k[2][0] != 0.0 || k[2][1] != 0.0 || (k[2][2] - 1.0).abs() > 1e-12 {
            return Err(InputError::new(
                "camera.K",
                "expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]]",
            ));
        }
        let r = self.rotation();
        let err = (r.transpose() * r - DMat3::IDENTITY)
            .to_cols_array()
            .iter()
            .fold(0.0_f64, |m, v| m.max(v.abs()));
        if err > ROTATION_TOLERANCE || r.determinant() < 0.0 {
            return Err(InputError::new(
                "camera.R",
                format!("expected a rotation matrix (RᵀR = I, det = +1); |RᵀR - I| = {err:.2e}"),
            ));
        }
        Ok(())
    }

    /// R as a glam matrix (glam is column-major; `self.r` is row-major).
    pub fn rotation(&self) -> DMat3 {
        DMat3::from_cols_array_2d(&self.r).transpose()
    }

    pub fn translation(&self) -> DVec3 {
        DVec3::from_array(self.t)
    }

    /// The camera centre in world coordinates, −Rᵀt.
    pub fn centre(&self) -> DVec3 {
        -(self.rotation().transpose() * self.translation())
    }

    /// World to camera frame, `[R | t]`.
    pub fn camera_from_world(&self) -> DMat4 {
        let r = self.rotation();
        DMat4::from_cols(
            r.x_axis.extend(0.0),
            r.y_axis.extend(0.0),
            r.z_axis.extend(0.0),
            self.translation().extend(1.0),
        )
    }

    /// Camera frame to wgpu clip space for this image size, so that the
    /// rasterizer's pixel centres (i + ½ in framebuffer coordinates) land on
    /// image coordinates i: `x_ndc = (2u + 1)/W − 1`, `y_ndc = 1 − (2v + 1)/H`.
    pub fn clip_from_camera(&self, depth: DepthRange) -> DMat4 {
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        let k = &self.k;
        let (fx, s, cx, fy, cy) = (k[0][0], k[0][1], k[0][2], k[1][1], k[1][2]);
        let (n, f) = (depth.near, depth.far);
        // Rows of the matrix acting on (Xc, Yc, Zc, 1).
        let row_x = DVec4::new(2.0 * fx / w, 2.0 * s / w, (2.0 * cx + 1.0) / w - 1.0, 0.0);
        let row_y = DVec4::new(0.0, -2.0 * fy / h, 1.0 - (2.0 * cy + 1.0) / h, 0.0);
        let row_z = DVec4::new(0.0, 0.0, f / (f - n), -f * n / (f - n));
        let row_w = DVec4::new(0.0, 0.0, 1.0, 0.0);
        DMat4::from_cols(row_x, row_y, row_z, row_w).transpose()
    }

    fn clip_from_world_f64(&self, depth: DepthRange) -> DMat4 {
        self.clip_from_camera(depth) * self.camera_from_world()
    }

    /// World to clip, computed in f64 and rounded once.
    pub fn clip_from_world(&self, depth: DepthRange) -> Mat4 {
        self.clip_from_world_f64(depth).as_mat4()
    }

    /// Clip (NDC x, y, depth, 1) back to world, inverted in f64.
    pub fn world_from_clip(&self, depth: DepthRange) -> Mat4 {
        self.clip_from_world_f64(depth).inverse().as_mat4()
    }

    /// A depth range that holds every point within `radius` of `centre`
    /// (world), with the near plane kept in front of the camera.
    pub fn depth_range_for(&self, centre: Vec3, radius: f32) -> DepthRange {
        let zc = (self.camera_from_world() * centre.as_dvec3().extend(1.0)).z;
        let radius = f64::from(radius).max(1e-6);
        let far = (zc + radius) * 1.01;
        let near = (zc - radius).max(far * 1e-4) * 0.99;
        DepthRange {
            near: near.max(1e-6),
            far: far.max(near * 2.0 + 1e-6),
        }
    }

    /// Projects world points to image coordinates (for tests and UVs).
    pub fn project(&self, p: DVec3) -> Option<(f64, f64)> {
        let xc = self.rotation() * p + self.translation();
        if xc.z <= 0.0 {
            return None;
        }
        let k = &self.k;
        let u = k[0][0] * xc.x / xc.z + k[0][1] * xc.y / xc.z + k[0][2];
        let v = k[1][1] * xc.y / xc.z + k[1][2];
        Some((u, v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> Camera {
        Camera {
            k: [[500.0, 0.0, 63.5], [0.0, 500.0, 31.5], [0.0, 0.0, 1.0]],
            r: [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
            t: [1.0, 2.0, 100.0],
            width: 128,
            height: 64,
        }
    }

    #[test]
    fn pixel_centres_map_to_ndc_centres() {
        let c = cam();
        let m = c.clip_from_world(c.depth_range_for(Vec3::ZERO, 10.0));
        let p = DVec3::new(3.0, -4.0, 2.0);
        let (u, v) = c.project(p).expect("in front");
        let clip = m.as_dmat4() * p.extend(1.0);
        let (xn, yn) = (clip.x / clip.w, clip.y / clip.w);
        assert!((xn - ((2.0 * u + 1.0) / 128.0 - 1.0)).abs() < 1e-6);
        assert!((yn - (1.0 - (2.0 * v + 1.0) / 64.0)).abs() < 1e-6);
        let zn = clip.z / clip.w;
        assert!((0.0..=1.0).contains(&zn));
    }

    #[test]
    fn rejects_bad_rotation_and_nan() {
        let mut c = cam();
        c.r[0][0] = 2.0;
        assert!(c.validate().is_err());
        let mut c = cam();
        c.t[1] = f64::NAN;
        assert!(c.validate().is_err());
        assert!(cam().validate().is_ok());
    }
}
