//! Camera calibration: pinhole intrinsics (as RealSense reports them) and the camera's pose in the
//! robot's base frame (from a hand-eye calibration on the real rig, exact in the sim). Detectors
//! use both to turn pixels into millimetres on the table.

/// Pinhole intrinsics in pixels (distortion is ignored: D400 colour streams report none worth
/// correcting at 224×224).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length along x, pixels.
    pub fx: f32,
    /// Focal length along y, pixels.
    pub fy: f32,
    /// Principal point x, pixels from the left edge.
    pub ppx: f32,
    /// Principal point y, pixels from the top edge.
    pub ppy: f32,
    /// Image width the intrinsics belong to.
    pub width: usize,
    /// Image height the intrinsics belong to.
    pub height: usize,
}

/// Where a camera is: its optical centre and axes in the robot's base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// Optical centre, mm.
    pub eye: [f32; 3],
    /// Unit vector of the image's +x (right).
    pub right: [f32; 3],
    /// Unit vector of the image's +y (down).
    pub down: [f32; 3],
    /// Unit vector of the optical axis (forward).
    pub forward: [f32; 3],
}

impl CameraPose {
    /// The pose of a camera at `eye` looking at `target`, with `up` (roughly) up in the image:
    /// how a person describes a mounted camera after measuring it.
    pub fn looking_at(eye: [f32; 3], target: [f32; 3], up: [f32; 3]) -> Self {
        let norm = |v: [f32; 3]| {
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-9);
            v.map(|x| x / l)
        };
        let cross = |a: [f32; 3], b: [f32; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let forward = norm([target[0] - eye[0], target[1] - eye[1], target[2] - eye[2]]);
        let right = norm(cross(forward, up));
        let image_up = cross(right, forward);
        CameraPose {
            eye,
            right,
            down: image_up.map(|v| -v),
            forward,
        }
    }
}

/// Intrinsics plus pose: enough to map a pixel and its depth to a point on the robot's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    /// Intrinsics.
    pub intrinsics: Intrinsics,
    /// Pose.
    pub pose: CameraPose,
}

impl CameraModel {
    /// The ray through the centre of pixel (x, y), as a direction whose forward component is 1
    /// (so `eye + ray * depth` is the point at that optical-axis depth).
    pub fn ray(&self, x: usize, y: usize) -> [f32; 3] {
        let i = &self.intrinsics;
        let a = (x as f32 + 0.5 - i.ppx) / i.fx;
        let b = (y as f32 + 0.5 - i.ppy) / i.fy;
        let p = &self.pose;
        [0, 1, 2].map(|k| p.forward[k] + a * p.right[k] + b * p.down[k])
    }

    /// The point seen at pixel (x, y) at optical-axis depth `depth_mm`.
    pub fn point(&self, x: usize, y: usize, depth_mm: f32) -> [f32; 3] {
        let r = self.ray(x, y);
        [0, 1, 2].map(|k| self.pose.eye[k] + r[k] * depth_mm)
    }

    /// Where the ray through pixel (x, y) meets the horizontal plane at height `z`, with the
    /// plane's area that pixel covers (mm²), or `None` if the ray runs away from it.
    pub fn on_plane(&self, x: usize, y: usize, z: f32) -> Option<([f32; 3], f32)> {
        let r = self.ray(x, y);
        if r[2].abs() < 1e-6 {
            return None;
        }
        let t = (z - self.pose.eye[2]) / r[2];
        if t <= 0.0 {
            return None;
        }
        let p = [0, 1, 2].map(|k| self.pose.eye[k] + r[k] * t);
        // The pixel's solid angle is 1/(fx·fy·|r|³); at range t·|r| and incidence cos = |r_z|/|r|
        // that covers t²/(fx·fy·|r_z|) of the plane.
        let area = t * t / (self.intrinsics.fx * self.intrinsics.fy * r[2].abs());
        Some((p, area))
    }

    /// Projects a point to pixel coordinates (continuous, top-left corner is 0,0), `None` behind
    /// the camera.
    pub fn project(&self, p: [f32; 3]) -> Option<[f32; 2]> {
        let d = [0, 1, 2].map(|k| p[k] - self.pose.eye[k]);
        let dot = |v: [f32; 3]| d[0] * v[0] + d[1] * v[1] + d[2] * v[2];
        let z = dot(self.pose.forward);
        if z <= 1.0 {
            return None;
        }
        let i = &self.intrinsics;
        Some([
            i.ppx + i.fx * dot(self.pose.right) / z,
            i.ppy + i.fy * dot(self.pose.down) / z,
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> CameraModel {
        CameraModel {
            intrinsics: Intrinsics {
                fx: 300.0,
                fy: 300.0,
                ppx: 112.0,
                ppy: 112.0,
                width: 224,
                height: 224,
            },
            // Looking straight down from 1 m.
            pose: CameraPose {
                eye: [0.0, 0.0, 1000.0],
                right: [0.0, -1.0, 0.0],
                down: [-1.0, 0.0, 0.0],
                forward: [0.0, 0.0, -1.0],
            },
        }
    }

    #[test]
    fn project_and_back() {
        let m = model();
        let p = [30.0, -20.0, 100.0];
        let px = m.project(p).unwrap();
        let (x, y) = (px[0].floor() as usize, px[1].floor() as usize);
        let (q, area) = m.on_plane(x, y, 100.0).unwrap();
        // Within the footprint of one pixel: 900 mm / 300 px = 3 mm.
        assert!(
            (q[0] - p[0]).abs() < 3.0 && (q[1] - p[1]).abs() < 3.0,
            "{q:?}"
        );
        let near_centre = (900.0f32 / 300.0).powi(2);
        assert!((area - near_centre).abs() / near_centre < 0.02, "{area}");
        let d = m.point(x, y, 900.0);
        assert!((d[2] - 100.0).abs() < 1e-3);
    }
}
