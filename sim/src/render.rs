//! The sim cameras: a small software rasteriser (flat-shaded triangles, z-buffer, perspective) that
//! draws the scene — table, reach target, sink, objects, gripper — from the real setup's
//! viewpoints: a third-person front camera, and a top view for kitchen. Deterministic: the same
//! scene gives the same bytes.

use crate::scene::{Object, Rgb, Scene, Shape, TABLE_Z};
use fowm_camera::calibration::{CameraModel, CameraPose, Intrinsics};

/// One camera: where it is, where it looks, its field of view and image size.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// Name (`front`, `top`).
    pub name: &'static str,
    /// Eye position, mm.
    pub eye: [f32; 3],
    /// Point looked at, mm.
    pub look_at: [f32; 3],
    /// Up direction.
    pub up: [f32; 3],
    /// Vertical field of view, degrees.
    pub fov_deg: f32,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
}

impl Camera {
    /// The third-person front camera: in front of the table, looking back at the workspace.
    pub fn front(size: usize) -> Self {
        Camera {
            name: "front",
            eye: [850.0, 250.0, 520.0],
            look_at: [350.0, 0.0, 150.0],
            up: [0.0, 0.0, 1.0],
            fov_deg: 42.0,
            width: size,
            height: size,
        }
    }

    /// The top view (kitchen), looking straight down at the workspace.
    pub fn top(size: usize) -> Self {
        Camera {
            name: "top",
            eye: [350.0, 0.0, 1100.0],
            look_at: [350.0, 0.0, 100.0],
            up: [1.0, 0.0, 0.0],
            fov_deg: 38.0,
            width: size,
            height: size,
        }
    }

    /// Its calibration: the intrinsics and pose the renderer uses, exactly.
    pub fn model(&self) -> CameraModel {
        let focal = (self.height as f32 / 2.0) / (self.fov_deg.to_radians() / 2.0).tan();
        CameraModel {
            intrinsics: Intrinsics {
                fx: focal,
                fy: focal,
                ppx: self.width as f32 / 2.0,
                ppy: self.height as f32 / 2.0,
                width: self.width,
                height: self.height,
            },
            pose: CameraPose::looking_at(self.eye, self.look_at, self.up),
        }
    }

    /// The cameras a task's names ask for, at `size` × `size`.
    pub fn for_names(names: &[&str], size: usize) -> Vec<Camera> {
        names
            .iter()
            .map(|n| {
                if *n == "top" {
                    Camera::top(size)
                } else {
                    Camera::front(size)
                }
            })
            .collect()
    }
}

/// An RGB8 image, row-major.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// `width * height * 3` bytes.
    pub rgb: Vec<u8>,
}

impl Image {
    /// The pixel at (x, y).
    pub fn pixel(&self, x: usize, y: usize) -> Rgb {
        let i = (y * self.width + x) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// How many pixels `pred` accepts.
    pub fn count(&self, pred: impl Fn(Rgb) -> bool) -> usize {
        self.rgb
            .chunks(3)
            .filter(|p| pred([p[0], p[1], p[2]]))
            .count()
    }
}

const SKY: Rgb = [235, 235, 240];
const TABLE: Rgb = [196, 164, 120];
const SINK: Rgb = [90, 95, 105];
const METAL: Rgb = [70, 70, 75];
const LIGHT: [f32; 3] = [0.35, 0.25, 0.9];

type V3 = [f32; 3];

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: V3) -> V3 {
    let l = dot(a, a).sqrt().max(1e-9);
    [a[0] / l, a[1] / l, a[2] / l]
}

/// Depth along the optical axis, millimetres, as a RealSense Z16 stream gives it (0 = nothing
/// there, the background).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DepthImage {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// `width * height` values, row-major.
    pub mm: Vec<u16>,
}

/// Renders `scene` from `cam`.
pub fn render(scene: &Scene, cam: &Camera) -> Image {
    render_rgbd(scene, cam).0
}

/// Renders `scene` from `cam`, with the depth of every pixel (rounded to whole millimetres).
pub fn render_rgbd(scene: &Scene, cam: &Camera) -> (Image, DepthImage) {
    let mut r = Raster::new(cam);
    // Table, with a hole where the sink is.
    let (x0, x1, y0, y1) = (0.0, 900.0, -450.0, 450.0);
    match scene.sink {
        Some(s) => {
            let (sx0, sx1) = (s.centre[0] - s.half[0], s.centre[0] + s.half[0]);
            let (sy0, sy1) = (s.centre[1] - s.half[1], s.centre[1] + s.half[1]);
            r.quad_z(x0, sx0, y0, y1, TABLE_Z, TABLE);
            r.quad_z(sx1, x1, y0, y1, TABLE_Z, TABLE);
            r.quad_z(sx0, sx1, y0, sy0, TABLE_Z, TABLE);
            r.quad_z(sx0, sx1, sy1, y1, TABLE_Z, TABLE);
            r.quad_z(sx0, sx1, sy0, sy1, s.z, SINK);
            r.box_walls([sx0, sy0, s.z], [sx1, sy1, TABLE_Z], SINK);
        }
        None => r.quad_z(x0, x1, y0, y1, TABLE_Z, TABLE),
    }
    if let Some(t) = scene.target {
        let c = t.centre;
        r.quad_z(
            c[0] - t.half[0],
            c[0] + t.half[0],
            c[1] - t.half[1],
            c[1] + t.half[1],
            TABLE_Z + 0.5,
            [40, 70, 200],
        );
    }
    for o in &scene.objects {
        r.object(o);
    }
    // The gripper: two fingers at the current opening, a wrist above, the arm's last link.
    let [ex, ey, ez] = scene.ee;
    let half = scene.opening / 2.0;
    for side in [-1.0f32, 1.0] {
        let y = ey + side * (half + 4.0);
        r.cuboid(
            [ex - 8.0, y - 4.0, ez - 5.0],
            [ex + 8.0, y + 4.0, ez + 45.0],
            METAL,
        );
    }
    r.cuboid(
        [ex - 15.0, ey - half - 10.0, ez + 45.0],
        [ex + 15.0, ey + half + 10.0, ez + 70.0],
        METAL,
    );
    r.prism([ex, ey, ez + 70.0], 30.0, 230.0, 12, [200, 200, 205]);
    let mm = r
        .depth
        .iter()
        .map(|&z| {
            if z.is_finite() {
                z.round().clamp(1.0, u16::MAX as f32) as u16
            } else {
                0
            }
        })
        .collect();
    let depth = DepthImage {
        width: r.image.width,
        height: r.image.height,
        mm,
    };
    (r.image, depth)
}

struct Raster {
    image: Image,
    depth: Vec<f32>,
    view: [[f32; 3]; 3],
    eye: V3,
    focal: f32,
}

impl Raster {
    fn new(cam: &Camera) -> Self {
        let f = norm(sub(cam.look_at, cam.eye));
        let s = norm(cross(f, cam.up));
        let u = cross(s, f);
        let focal = (cam.height as f32 / 2.0) / (cam.fov_deg.to_radians() / 2.0).tan();
        let mut rgb = Vec::with_capacity(cam.width * cam.height * 3);
        for _ in 0..cam.width * cam.height {
            rgb.extend_from_slice(&SKY);
        }
        Raster {
            image: Image {
                width: cam.width,
                height: cam.height,
                rgb,
            },
            depth: vec![f32::INFINITY; cam.width * cam.height],
            view: [s, u, f],
            eye: cam.eye,
            focal,
        }
    }

    /// World point to (pixel x, pixel y, depth); `None` behind the camera.
    fn project(&self, p: V3) -> Option<(f32, f32, f32)> {
        let d = sub(p, self.eye);
        let (x, y, z) = (
            dot(d, self.view[0]),
            dot(d, self.view[1]),
            dot(d, self.view[2]),
        );
        if z < 10.0 {
            return None;
        }
        let w = self.image.width as f32;
        let h = self.image.height as f32;
        Some((
            w / 2.0 + self.focal * x / z,
            h / 2.0 - self.focal * y / z,
            z,
        ))
    }

    fn triangle(&mut self, a: V3, b: V3, c: V3, colour: Rgb) {
        let n = norm(cross(sub(b, a), sub(c, a)));
        // Two-sided lighting: faces are lit by the light whichever way they point.
        let shade = 0.45 + 0.55 * dot(n, norm(LIGHT)).abs();
        let col = colour.map(|v| (v as f32 * shade).min(255.0) as u8);
        let (Some(pa), Some(pb), Some(pc)) = (self.project(a), self.project(b), self.project(c))
        else {
            return;
        };
        let area = (pb.0 - pa.0) * (pc.1 - pa.1) - (pb.1 - pa.1) * (pc.0 - pa.0);
        if area.abs() < 1e-6 {
            return;
        }
        let (w, h) = (self.image.width as i32, self.image.height as i32);
        let minx = pa.0.min(pb.0).min(pc.0).floor().max(0.0) as i32;
        let maxx = (pa.0.max(pb.0).max(pc.0).ceil() as i32).min(w - 1);
        let miny = pa.1.min(pb.1).min(pc.1).floor().max(0.0) as i32;
        let maxy = (pa.1.max(pb.1).max(pc.1).ceil() as i32).min(h - 1);
        for py in miny..=maxy {
            for px in minx..=maxx {
                let (x, y) = (px as f32 + 0.5, py as f32 + 0.5);
                let w0 = ((pb.0 - x) * (pc.1 - y) - (pb.1 - y) * (pc.0 - x)) / area;
                let w1 = ((pc.0 - x) * (pa.1 - y) - (pc.1 - y) * (pa.0 - x)) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                // Perspective-correct depth: interpolate 1/z.
                let inv = w0 / pa.2 + w1 / pb.2 + w2 / pc.2;
                let z = 1.0 / inv;
                let i = py as usize * self.image.width + px as usize;
                if z < self.depth[i] {
                    self.depth[i] = z;
                    self.image.rgb[i * 3..i * 3 + 3].copy_from_slice(&col);
                }
            }
        }
    }

    fn quad(&mut self, a: V3, b: V3, c: V3, d: V3, colour: Rgb) {
        self.triangle(a, b, c, colour);
        self.triangle(a, c, d, colour);
    }

    fn quad_z(&mut self, x0: f32, x1: f32, y0: f32, y1: f32, z: f32, colour: Rgb) {
        self.quad([x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z], colour);
    }

    fn box_walls(&mut self, lo: V3, hi: V3, colour: Rgb) {
        let c = [
            [lo[0], lo[1]],
            [hi[0], lo[1]],
            [hi[0], hi[1]],
            [lo[0], hi[1]],
        ];
        for i in 0..4 {
            let (p, q) = (c[i], c[(i + 1) % 4]);
            self.quad(
                [p[0], p[1], lo[2]],
                [q[0], q[1], lo[2]],
                [q[0], q[1], hi[2]],
                [p[0], p[1], hi[2]],
                colour,
            );
        }
    }

    fn cuboid(&mut self, lo: V3, hi: V3, colour: Rgb) {
        self.box_walls(lo, hi, colour);
        self.quad_z(lo[0], hi[0], lo[1], hi[1], lo[2], colour);
        self.quad_z(lo[0], hi[0], lo[1], hi[1], hi[2], colour);
    }

    /// A vertical n-sided prism standing on `base` (centre of its bottom face).
    fn prism(&mut self, base: V3, radius: f32, height: f32, sides: usize, colour: Rgb) {
        let ring: Vec<[f32; 2]> = (0..sides)
            .map(|i| {
                let a = std::f32::consts::TAU * i as f32 / sides as f32;
                [base[0] + radius * a.cos(), base[1] + radius * a.sin()]
            })
            .collect();
        let (z0, z1) = (base[2], base[2] + height);
        for i in 0..sides {
            let (p, q) = (ring[i], ring[(i + 1) % sides]);
            self.quad(
                [p[0], p[1], z0],
                [q[0], q[1], z0],
                [q[0], q[1], z1],
                [p[0], p[1], z1],
                colour,
            );
            self.triangle(
                [base[0], base[1], z1],
                [p[0], p[1], z1],
                [q[0], q[1], z1],
                colour,
            );
            self.triangle(
                [base[0], base[1], z0],
                [q[0], q[1], z0],
                [p[0], p[1], z0],
                colour,
            );
        }
    }

    fn object(&mut self, o: &Object) {
        let p = o.position;
        match o.shape {
            Shape::HexPrism => self.prism(p, o.radius, o.height, 6, o.colour),
            Shape::OctPrism => self.prism(p, o.radius, o.height, 8, o.colour),
            Shape::Cylinder => self.prism(p, o.radius, o.height, 16, o.colour),
            Shape::Cube => {
                let r = o.radius;
                self.cuboid(
                    [p[0] - r, p[1] - r, p[2]],
                    [p[0] + r, p[1] + r, p[2] + o.height],
                    o.colour,
                )
            }
            Shape::Bottle => {
                self.prism(p, o.radius, o.height * 0.65, 14, o.colour);
                let neck = o.grip_point();
                self.prism(
                    [neck[0], neck[1], p[2] + o.height * 0.65],
                    o.grip_width / 2.0,
                    o.height * 0.35,
                    10,
                    o.colour,
                );
                // The neck is off the body's axis: a bridge joins them.
                self.cuboid(
                    [p[0].min(neck[0]), p[1] - 6.0, p[2] + o.height * 0.55],
                    [p[0].max(neck[0]), p[1] + 6.0, p[2] + o.height * 0.65],
                    o.colour,
                );
            }
            Shape::Pot | Shape::Teapot => {
                self.prism(p, o.radius, o.height, 18, o.colour);
                let g = o.grip_point();
                let w = o.grip_width / 2.0;
                self.cuboid(
                    [g[0].min(p[0]), g[1] - w, g[2] - 6.0],
                    [g[0].max(p[0]), g[1] + w, g[2] + 6.0],
                    o.colour,
                );
                if o.shape == Shape::Teapot {
                    // A spout on the far side.
                    self.cuboid(
                        [p[0] + o.radius - 5.0, p[1] - 6.0, p[2] + 20.0],
                        [p[0] + o.radius + 35.0, p[1] + 6.0, p[2] + 35.0],
                        o.colour,
                    );
                }
            }
        }
    }
}

/// Writes images side by side into one PNG (so a person can look at every camera at once).
pub fn write_png(path: &std::path::Path, images: &[Image]) -> std::io::Result<()> {
    let h = images.iter().map(|i| i.height).max().unwrap_or(0);
    let w: usize = images.iter().map(|i| i.width).sum();
    let mut rgb = vec![255u8; w * h * 3];
    let mut x0 = 0;
    for img in images {
        for y in 0..img.height {
            let src = &img.rgb[y * img.width * 3..(y + 1) * img.width * 3];
            let at = (y * w + x0) * 3;
            rgb[at..at + src.len()].copy_from_slice(src);
        }
        x0 += img.width;
    }
    let file = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut enc = png::Encoder::new(file, w as u32, h as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(std::io::Error::other)?;
    writer
        .write_image_data(&rgb)
        .map_err(std::io::Error::other)?;
    writer.finish().map_err(std::io::Error::other)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::TaskSpec;

    fn reddish(p: Rgb) -> bool {
        p[0] > 90 && p[1] < 60 && p[2] < 60
    }

    fn blueish(p: Rgb) -> bool {
        p[2] > 90 && p[0] < 60 && p[1] < 100
    }

    #[test]
    fn deterministic_at_both_sizes() {
        let s = TaskSpec::parse("pick", "base").unwrap().start(1);
        for size in [224, 84] {
            let a = render(&s, &Camera::front(size));
            assert_eq!(
                (a.width, a.height, a.rgb.len()),
                (size, size, size * size * 3)
            );
            assert_eq!(a, render(&s, &Camera::front(size)));
        }
    }

    #[test]
    fn the_cameras_see_the_objects_and_the_target() {
        let t = TaskSpec::parse("reach", "base").unwrap();
        let s = t.start(2);
        let front = render(&s, &Camera::front(224));
        assert!(front.count(reddish) > 100, "the red prism is visible");
        let top = render(&s, &Camera::top(224));
        assert!(
            top.count(blueish) > 100,
            "the blue target is visible from the top"
        );
        // Moving the object changes the picture where it was.
        let mut moved = s.clone();
        moved.update([s.ee[0] + 60.0, s.ee[1], s.ee[2]], 440.0);
        assert_ne!(render(&moved, &Camera::front(224)), front);
    }

    #[test]
    fn colour_variant_is_green_and_kitchen_has_two_views() {
        let s = TaskSpec::parse("pick", "colour").unwrap().start(4);
        let img = render(&s, &Camera::front(224));
        assert!(img.count(|p| p[1] > 90 && p[0] < 60 && p[2] < 80) > 100);
        assert_eq!(img.count(reddish), 0);
        let k = TaskSpec::parse("kitchen", "base").unwrap();
        let cams = Camera::for_names(k.cameras(), 84);
        assert_eq!(
            cams.iter().map(|c| c.name).collect::<Vec<_>>(),
            ["front", "top"]
        );
    }
}
