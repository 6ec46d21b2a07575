//! The scene on the table: objects the gripper can hold, the reach target, the kitchen's sink, and
//! the kinematic rules that move them — a closed gripper around an object holds it, a held object
//! follows the end-effector, an object let go drops onto whatever is under it. It is ground truth
//! for rewards and (later) what the cameras render; it claims no dynamics beyond that.
//!
//! Coordinates are the robot's base frame in millimetres; the end-effector position is the point
//! between the fingertips.

/// Height of the table top, mm (the bottom face of the paper's workspace cube).
pub const TABLE_Z: f32 = 100.0;
/// Gripper opening per gripper pulse: 850 pulses ≈ 85 mm.
pub const MM_PER_PULSE: f32 = 0.1;

/// An RGB colour.
pub type Rgb = [u8; 3];
/// The red of the paper's prisms.
pub const RED: Rgb = [200, 30, 30];
/// The green of the colour variant's prism.
pub const GREEN: Rgb = [40, 170, 60];
/// The blue of the reach target.
pub const BLUE: Rgb = [40, 70, 200];

/// What an object looks like.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// A hexagonal prism (the paper's red block).
    HexPrism,
    /// An octagonal prism (the colour variant).
    OctPrism,
    /// A small bottle, held by its neck so its bottom is not under the end-effector.
    Bottle,
    /// A cube (pick distractor).
    Cube,
    /// A cylinder (pick distractor).
    Cylinder,
    /// A pot with a handle (kitchen).
    Pot,
    /// A teapot (kitchen distractor).
    Teapot,
}

/// One object.
#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    /// Name, for logs and ground truth (`target`, `distractor-1`, ...).
    pub name: &'static str,
    /// Its look.
    pub shape: Shape,
    /// Its colour.
    pub colour: Rgb,
    /// Centre of its bottom face.
    pub position: [f32; 3],
    /// Half its width (radius for round shapes), mm.
    pub radius: f32,
    /// Height, mm.
    pub height: f32,
    /// Where the gripper holds it, relative to `position` (the handle of a pot, the neck of a
    /// bottle); the width there is `grip_width`.
    pub grip_offset: [f32; 3],
    /// Width between the fingers when holding it, mm.
    pub grip_width: f32,
}

impl Object {
    /// Where the grip point is now.
    pub fn grip_point(&self) -> [f32; 3] {
        [
            self.position[0] + self.grip_offset[0],
            self.position[1] + self.grip_offset[1],
            self.position[2] + self.grip_offset[2],
        ]
    }
}

/// A rectangle on (or below) the table: the reach target, the sink.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Area {
    /// Centre (x, y), mm.
    pub centre: [f32; 2],
    /// Half side (x, y), mm.
    pub half: [f32; 2],
    /// Surface height, mm.
    pub z: f32,
}

impl Area {
    /// Whether (x, y) lies over the area.
    pub fn covers(&self, x: f32, y: f32) -> bool {
        (x - self.centre[0]).abs() <= self.half[0] && (y - self.centre[1]).abs() <= self.half[1]
    }
}

/// Everything on the table, and what the gripper holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Objects; index 0 is the one the task is about.
    pub objects: Vec<Object>,
    /// The reach target (reach only).
    pub target: Option<Area>,
    /// The sink (kitchen only), whose floor is below the table.
    pub sink: Option<Area>,
    /// End-effector position.
    pub ee: [f32; 3],
    /// Gripper opening, mm.
    pub opening: f32,
    /// Index of the held object.
    pub held: Option<usize>,
}

impl Scene {
    /// Moves the end-effector and sets the gripper (pulses, 0 closed … 850 open), then applies
    /// the grasp, carry and drop rules. A closing gripper stops at the width of what it holds.
    pub fn update(&mut self, ee: [f32; 3], gripper_pulses: f32) {
        self.ee = ee;
        let commanded = (gripper_pulses * MM_PER_PULSE).max(0.0);
        match self.held {
            Some(i) => {
                let width = self.objects[i].grip_width;
                if commanded > width + 5.0 {
                    self.held = None;
                    self.opening = commanded;
                    self.drop_object(i);
                } else {
                    self.opening = width;
                    self.carry(i);
                }
            }
            None => {
                let before = self.opening;
                self.opening = commanded;
                if let Some(i) = self.graspable(before) {
                    self.held = Some(i);
                    self.opening = self.objects[i].grip_width;
                    // Closing fingers centre the object between them, but do not slide it up
                    // or down: it is held at the height it was grasped.
                    let o = &mut self.objects[i];
                    o.grip_offset[2] = (self.ee[2] - o.position[2]).clamp(5.0, o.height);
                }
            }
        }
    }

    /// Attaches object `i` to the gripper as if just grasped (reach starts this way).
    pub fn hold(&mut self, i: usize) {
        self.held = Some(i);
        self.opening = self.objects[i].grip_width;
        self.carry(i);
    }

    /// The object between the fingers of a gripper that just closed (from wider than its width
    /// to its width or less), if any. A gripper that arrives already closed grasps nothing.
    fn graspable(&self, before: f32) -> Option<usize> {
        self.objects.iter().position(|o| {
            let g = o.grip_point();
            let near = (g[0] - self.ee[0]).hypot(g[1] - self.ee[1]) <= o.grip_width / 2.0 + 5.0;
            let level = self.ee[2] >= o.position[2] + 5.0 && self.ee[2] <= o.position[2] + o.height;
            near && level && before > o.grip_width + 2.0 && self.opening <= o.grip_width + 2.0
        })
    }

    fn carry(&mut self, i: usize) {
        let o = &mut self.objects[i];
        let g = o.grip_offset;
        // The grip point rides with the end-effector.
        o.position = [self.ee[0] - g[0], self.ee[1] - g[1], self.ee[2] - g[2]];
    }

    fn drop_object(&mut self, i: usize) {
        let (x, y) = (self.objects[i].position[0], self.objects[i].position[1]);
        let floor = match self.sink {
            Some(s) if s.covers(x, y) => s.z,
            _ => TABLE_Z,
        };
        // It lands on the floor under it, or on top of another object there.
        let mut z = floor;
        for (j, o) in self.objects.iter().enumerate() {
            if j != i
                && (o.position[0] - x).hypot(o.position[1] - y) < o.radius + self.objects[i].radius
            {
                z = z.max(o.position[2] + o.height);
            }
        }
        self.objects[i].position[2] = z;
    }

    /// Height of object `i`'s bottom above the table, mm (negative in the sink).
    pub fn lift(&self, i: usize) -> f32 {
        self.objects[i].position[2] - TABLE_Z
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn prism(x: f32, y: f32) -> Object {
        Object {
            name: "target",
            shape: Shape::HexPrism,
            colour: RED,
            position: [x, y, TABLE_Z],
            radius: 25.0,
            height: 60.0,
            grip_offset: [0.0, 0.0, 40.0],
            grip_width: 44.0,
        }
    }

    fn scene() -> Scene {
        Scene {
            objects: vec![prism(350.0, 0.0)],
            target: None,
            sink: None,
            ee: [350.0, 0.0, 250.0],
            opening: 85.0,
            held: None,
        }
    }

    #[test]
    fn grasp_carry_release() {
        let mut s = scene();
        // Open gripper down at the object: not held.
        s.update([350.0, 0.0, 140.0], 850.0);
        assert_eq!(s.held, None);
        // Close: held, the fingers stop at the object's width.
        s.update([350.0, 0.0, 140.0], 0.0);
        assert_eq!(s.held, Some(0));
        assert_eq!(s.opening, 44.0);
        // Lift: it comes along.
        s.update([360.0, 10.0, 240.0], 0.0);
        assert!((s.lift(0) - 100.0).abs() < 1e-3, "{}", s.lift(0));
        assert_eq!(s.objects[0].position[0], 360.0);
        // Open: it drops back onto the table.
        s.update([360.0, 10.0, 240.0], 850.0);
        assert_eq!(s.held, None);
        assert_eq!(s.lift(0), 0.0);
    }

    #[test]
    fn an_object_is_held_at_the_height_it_was_grasped() {
        let mut s = scene();
        s.update([350.0, 0.0, 110.0], 850.0);
        s.update([350.0, 0.0, 110.0], 0.0);
        assert_eq!(s.held, Some(0));
        s.update([350.0, 0.0, 110.0], 0.0);
        assert_eq!(s.lift(0), 0.0, "grasping does not move it up or down");
        s.update([350.0, 0.0, 190.0], 0.0);
        assert!((s.lift(0) - 80.0).abs() < 1e-3, "{}", s.lift(0));
    }

    #[test]
    fn closing_beside_or_above_grasps_nothing() {
        let mut s = scene();
        s.update([420.0, 0.0, 140.0], 0.0);
        assert_eq!(s.held, None, "too far to the side");
        let mut s = scene();
        s.update([350.0, 0.0, 200.0], 0.0);
        assert_eq!(s.held, None, "above the object");
        // A gripper already closed cannot grasp on arrival.
        s.update([350.0, 0.0, 140.0], 0.0);
        assert_eq!(s.held, None);
    }

    #[test]
    fn things_let_go_over_the_sink_fall_in() {
        let mut s = scene();
        s.sink = Some(Area {
            centre: [450.0, 100.0],
            half: [80.0, 80.0],
            z: TABLE_Z - 80.0,
        });
        s.update([350.0, 0.0, 140.0], 850.0);
        s.update([350.0, 0.0, 140.0], 0.0);
        s.update([450.0, 100.0, 200.0], 0.0);
        s.update([450.0, 100.0, 200.0], 850.0);
        assert_eq!(s.lift(0), -80.0);
    }
}
