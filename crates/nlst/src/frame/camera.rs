//! A pinhole or orthographic camera.

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::trace::Ray;

fn default_up() -> DVec3 {
    DVec3::Y
}

fn default_fov() -> f64 {
    45.0
}

/// A camera looking from `eye` at `target`: a pinhole, or orthographic where
/// `orthographic_height` is given.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    /// Position.
    pub eye: DVec3,
    /// The point looked at (the image centre).
    pub target: DVec3,
    /// Up direction, not parallel to the view direction.
    #[serde(default = "default_up")]
    pub up: DVec3,
    /// Vertical field of view in degrees, in (0, 180).
    #[serde(default = "default_fov")]
    pub fov_y_degrees: f64,
    /// Orthographic: the height of the view in world units (rays parallel to
    /// the view direction, starting on the plane through `eye`); then
    /// `fov_y_degrees` is unused.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orthographic_height: Option<f64>,
}

impl Camera {
    /// A camera at `eye` looking at `target`, Y up, 45° field of view.
    pub fn look_at(eye: DVec3, target: DVec3) -> Self {
        Camera { eye, target, up: DVec3::Y, fov_y_degrees: default_fov(), orthographic_height: None }
    }

    /// This camera made orthographic, `height` world units tall.
    pub fn orthographic(self, height: f64) -> Self {
        Camera { orthographic_height: Some(height), ..self }
    }

    /// Checks the parameters; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        if !self.eye.is_finite() || !self.target.is_finite() || !self.up.is_finite() {
            return Err("camera: eye, target and up must be finite".to_string());
        }
        // Relative to where the camera is, so tiny and far scenes are judged alike.
        let forward = self.target - self.eye;
        let scale = self.eye.abs().max(self.target.abs()).max_element();
        if !(forward.length() > 1e-12 * scale && forward.normalize().is_finite()) {
            return Err("camera.target must differ from camera.eye".to_string());
        }
        if forward.normalize().cross(self.up.normalize_or_zero()).length() < 1e-9 {
            return Err("camera.up must not be parallel to the view direction".to_string());
        }
        if let Some(height) = self.orthographic_height {
            let scale = self.eye.abs().max(self.target.abs()).max_element().max(1.0);
            if !(height.is_finite() && height > 1e-12 * scale && height < 1e12 * scale) {
                return Err(format!(
                    "camera.orthographic_height must be positive and finite, within 1e±12 of the scene's scale, got {height}"
                ));
            }
        } else if !(self.fov_y_degrees > 0.0 && self.fov_y_degrees < 180.0) {
            return Err(format!("camera.fov_y_degrees must be in (0, 180), got {}", self.fov_y_degrees));
        }
        Ok(())
    }

    /// The ray through the centre of pixel `(x, y)` (from the top-left) of a
    /// `width × height` image.
    pub fn ray(&self, x: u32, y: u32, width: u32, height: u32) -> Ray {
        let forward = (self.target - self.eye).normalize();
        let right = forward.cross(self.up).normalize();
        let up = right.cross(forward);
        let (w, h) = (width.max(1) as f64, height.max(1) as f64);
        // Through the pixel centre, in [-1, 1] across the image (y up).
        let u = ((x as f64 + 0.5) / w * 2.0 - 1.0) * (w / h);
        let v = 1.0 - (y as f64 + 0.5) / h * 2.0;
        if let Some(view_height) = self.orthographic_height {
            let half = view_height * 0.5;
            return Ray {
                origin: self.eye + (right * u + up * v) * half,
                dir: forward,
                pixel_angle: 0.0,
                pixel_width: view_height / h,
            };
        }
        let half = (self.fov_y_degrees.to_radians() * 0.5).tan();
        Ray::perspective(
            self.eye,
            (forward + (right * u + up * v) * half).normalize(),
            self.fov_y_degrees.to_radians() / h,
        )
    }
}
