//! 64x64 RGB frames of a plant's state, from a fixed camera per plant, for learning from
//! pixels: pure `f32` arithmetic on `libm`, no heap, no display, the same bytes on every
//! machine for the same state.
//!
//! Each shape is drawn by its signed distance: a pixel takes `clamp(0.5 - d, 0, 1)` of the
//! shape's colour, `d` the distance in pixels from the pixel's centre to the shape's edge
//! (negative inside), which anti-aliases edges without supersampling. Only the pixels of a
//! shape's bounding box are visited, so a frame costs a few thousand distance evaluations.
//!
//! | plant | camera | drawn |
//! | --- | --- | --- |
//! | pendulum | front, pivot in the centre, 2.5 m wide | rod and pivot |
//! | cartpole swing-up | DMC's `fixed` camera: front, the cart's height, 3.3 m wide | rail, cart, pole |
//! | reacher | top-down, base in the centre, 0.5 m wide | arena, target, both links, fingertip |
//! | mountain car | the whole valley, 1.9 m wide | hill, flag, car |
//!
//! ```
//! use envs::render::{Frame, Render};
//! use envs::{Plant, pendulum::Pendulum};
//! let mut pendulum = Pendulum::default();
//! pendulum.set_state(&[0.0, 0.0]); // upright
//! let mut frame = Frame::new();
//! pendulum.render(&mut frame);
//! // The rod covers the column above the pivot and leaves the bottom row background.
//! assert_ne!(frame.pixel(32, 20), frame.pixel(32, 60));
//! ```

use crate::cartpole_swingup::{CartpoleSwingup, RAIL};
use crate::mountain_car::{GOAL_POSITION, MAX_POSITION, MIN_POSITION, MountainCar};
use crate::pendulum::Pendulum;
use crate::reacher::{LINK, Reacher, TARGET_RADIUS, TIP};
use crate::{AnyEnv, Episode, Plant};

/// Width and height of a frame, pixels: the paper's 64x64 (Lillicrap et al. 2015, section 4).
pub const SIDE: usize = 64;
/// Bytes of a frame: `SIDE * SIDE` pixels of red, green and blue.
pub const FRAME_BYTES: usize = SIDE * SIDE * 3;

/// An RGB image, row-major from the top-left pixel, one byte per channel.
///
/// ```
/// let frame = envs::render::Frame::new();
/// assert_eq!(frame.rgb().len(), envs::render::FRAME_BYTES);
/// assert_eq!(frame.pixel(0, 0), [0, 0, 0]);
/// ```
#[derive(Clone, PartialEq, Eq)]
pub struct Frame {
    rgb: [u8; FRAME_BYTES],
}

impl Default for Frame {
    fn default() -> Self {
        Self::new()
    }
}

impl core::fmt::Debug for Frame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "Frame({SIDE}x{SIDE})")
    }
}

impl Frame {
    /// A black frame.
    pub const fn new() -> Self {
        Frame {
            rgb: [0; FRAME_BYTES],
        }
    }

    /// A frame of these pixels (a camera's, say): row-major from the top-left, `[r, g, b]`
    /// each.
    ///
    /// ```
    /// use envs::render::{FRAME_BYTES, Frame};
    /// let white = Frame::from_rgb([255; FRAME_BYTES]);
    /// assert_eq!(white.pixel(3, 4), [255, 255, 255]);
    /// ```
    pub const fn from_rgb(rgb: [u8; FRAME_BYTES]) -> Self {
        Frame { rgb }
    }

    /// The pixels, row-major from the top-left, `[r, g, b]` each.
    pub fn rgb(&self) -> &[u8; FRAME_BYTES] {
        &self.rgb
    }

    /// The pixel in column `x`, row `y` (from the top); black outside the frame.
    ///
    /// ```
    /// assert_eq!(envs::render::Frame::new().pixel(99, 0), [0, 0, 0]);
    /// ```
    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        if x >= SIDE || y >= SIDE {
            return [0; 3];
        }
        let i = (y * SIDE + x) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
}

/// A plant that draws its current state.
///
/// ```
/// use envs::render::{Frame, Render};
/// use envs::{Env, EnvId};
/// let mut env = EnvId::Reacher.make();
/// env.reset(Some(0), &mut [0.0; 10]).unwrap();
/// let (mut a, mut b) = (Frame::new(), Frame::new());
/// env.render(&mut a);
/// env.render(&mut b);
/// assert_eq!(a, b); // a pure function of the state
/// ```
pub trait Render {
    /// Overwrites every pixel of `frame` with a picture of the state. Never panics: a
    /// non-finite state draws what its finite parts place in view.
    fn render(&self, frame: &mut Frame);
}

type Colour = [u8; 3];

// The palette, chosen for contrast between the moving parts and everything else.
const SKY: Colour = [28, 36, 54];
const FLOOR: Colour = [74, 84, 96];
const ROD: Colour = [204, 77, 77];
const JOINT: Colour = [230, 230, 230];
const BODY: Colour = [86, 156, 214];
const TARGET: Colour = [92, 200, 96];

/// A square view of the plane: world `centre` (x right, y up) at the frame's centre,
/// `half_width` metres from it to each edge.
#[derive(Clone, Copy)]
struct Camera {
    centre: [f32; 2],
    half_width: f32,
}

struct Canvas<'a> {
    frame: &'a mut Frame,
    camera: Camera,
    /// Pixels per metre.
    scale: f32,
}

impl<'a> Canvas<'a> {
    fn new(frame: &'a mut Frame, camera: Camera, background: Colour) -> Self {
        for px in frame.rgb.chunks_exact_mut(3) {
            px.copy_from_slice(&background);
        }
        let scale = SIDE as f32 / (2.0 * camera.half_width);
        Canvas {
            frame,
            camera,
            scale,
        }
    }

    /// The world point at the centre of pixel `(x, y)`.
    fn world(&self, x: usize, y: usize) -> [f32; 2] {
        [
            self.camera.centre[0] + (x as f32 + 0.5 - SIDE as f32 / 2.0) / self.scale,
            self.camera.centre[1] - (y as f32 + 0.5 - SIDE as f32 / 2.0) / self.scale,
        ]
    }

    /// The pixel columns or rows `[lo, hi)` that world interval `[a, b]` (plus one pixel)
    /// touches along an axis whose world coordinate at pixel edge 0 is `origin`, increasing
    /// by `step` per pixel. Saturating casts keep NaN and infinities inside the frame.
    fn span(a: f32, b: f32, origin: f32, step: f32) -> (usize, usize) {
        let (p, q) = ((a - origin) / step, (b - origin) / step);
        let (lo, hi) = if p <= q { (p, q) } else { (q, p) };
        let lo = libm::floorf(lo - 1.0).max(0.0) as usize;
        let hi = (libm::ceilf(hi + 1.0) as usize).min(SIDE);
        (lo.min(SIDE), hi)
    }

    /// Blends `colour` over every pixel near the shape whose signed distance (metres,
    /// negative inside) is `distance`, within the world box `min..max`.
    fn shape(
        &mut self,
        min: [f32; 2],
        max: [f32; 2],
        colour: Colour,
        distance: impl Fn([f32; 2]) -> f32,
    ) {
        let half = SIDE as f32 / 2.0 / self.scale;
        let left = self.camera.centre[0] - half;
        let top = self.camera.centre[1] + half;
        let (x0, x1) = Self::span(min[0], max[0], left, 1.0 / self.scale);
        let (y0, y1) = Self::span(max[1], min[1], top, -1.0 / self.scale);
        for y in y0..y1 {
            for x in x0..x1 {
                let cover = (0.5 - distance(self.world(x, y)) * self.scale).clamp(0.0, 1.0);
                if cover > 0.0 {
                    let i = (y * SIDE + x) * 3;
                    for (c, &target) in self.frame.rgb[i..i + 3].iter_mut().zip(&colour) {
                        let mixed = *c as f32 + (target as f32 - *c as f32) * cover;
                        *c = libm::roundf(mixed) as u8;
                    }
                }
            }
        }
    }

    fn disc(&mut self, centre: [f32; 2], radius: f32, colour: Colour) {
        let [cx, cy] = centre;
        self.shape(
            [cx - radius, cy - radius],
            [cx + radius, cy + radius],
            colour,
            |[x, y]| libm::hypotf(x - cx, y - cy) - radius,
        );
    }

    /// The points within `radius` of the segment from `a` to `b`.
    fn capsule(&mut self, a: [f32; 2], b: [f32; 2], radius: f32, colour: Colour) {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let length2 = dx * dx + dy * dy;
        self.shape(
            [a[0].min(b[0]) - radius, a[1].min(b[1]) - radius],
            [a[0].max(b[0]) + radius, a[1].max(b[1]) + radius],
            colour,
            |[x, y]| {
                let (px, py) = (x - a[0], y - a[1]);
                let t = if length2 > 0.0 {
                    ((px * dx + py * dy) / length2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                libm::hypotf(px - t * dx, py - t * dy) - radius
            },
        );
    }

    /// An axis-aligned box around `centre` reaching `half` from it along each axis.
    fn rectangle(&mut self, centre: [f32; 2], half: [f32; 2], colour: Colour) {
        let [cx, cy] = centre;
        self.shape(
            [cx - half[0], cy - half[1]],
            [cx + half[0], cy + half[1]],
            colour,
            |[x, y]| {
                let (qx, qy) = ((x - cx).abs() - half[0], (y - cy).abs() - half[1]);
                libm::hypotf(qx.max(0.0), qy.max(0.0)) + qx.max(qy).min(0.0)
            },
        );
    }
}

/// Gymnasium's rod: 1 m from the pivot, 0.2 m thick, `theta = 0` up, positive anticlockwise.
impl Render for Pendulum {
    fn render(&self, frame: &mut Frame) {
        let theta = self.state()[0] as f32;
        let camera = Camera {
            centre: [0.0, 0.0],
            half_width: 1.25,
        };
        let mut canvas = Canvas::new(frame, camera, SKY);
        let tip = [-libm::sinf(theta), libm::cosf(theta)];
        canvas.capsule([0.0, 0.0], tip, 0.1, ROD);
        canvas.disc([0.0, 0.0], 0.05, JOINT);
    }
}

/// DMC's `cartpole.xml`: the rail at the cart's height, a 0.4 x 0.2 m cart, a pole of
/// 0.045 m radius; the `fixed` camera 4 m away with a 45 degree field of view sees 1.66 m
/// either side, so the cart leaves the picture near the rail's ends as it does in DMC.
impl Render for CartpoleSwingup {
    fn render(&self, frame: &mut Frame) {
        let (x, theta) = (self.state()[0] as f32, self.state()[1] as f32);
        let camera = Camera {
            centre: [0.0, 0.0],
            half_width: 1.66,
        };
        let mut canvas = Canvas::new(frame, camera, SKY);
        let rail = RAIL as f32;
        canvas.capsule([-rail, 0.0], [rail, 0.0], 0.02, FLOOR);
        canvas.rectangle([x, 0.0], [0.2, 0.1], BODY);
        let length = self.pole_length as f32;
        let tip = [x + length * libm::sinf(theta), length * libm::cosf(theta)];
        canvas.capsule([x, 0.0], tip, 0.045, ROD);
        canvas.disc([x, 0.0], 0.03, JOINT);
    }
}

/// From above, as `reacher.xml`'s top camera: the arena the target is drawn in, the links
/// (0.01 m radius) and the fingertip. The target is drawn with a 0.02 m radius, twice
/// `reacher.xml`'s 0.009 m, so that it covers more than a pixel at 64x64.
impl Render for Reacher {
    fn render(&self, frame: &mut Frame) {
        let s = self.state();
        let (q1, q2) = (s[0] as f32, s[1] as f32);
        let camera = Camera {
            centre: [0.0, 0.0],
            half_width: 0.25,
        };
        let mut canvas = Canvas::new(frame, camera, FLOOR);
        canvas.disc([0.0, 0.0], TARGET_RADIUS as f32 + 0.02, SKY);
        canvas.disc([s[4] as f32, s[5] as f32], 0.02, TARGET);
        let (link, tip) = (LINK as f32, TIP as f32);
        let elbow = [link * libm::cosf(q1), link * libm::sinf(q1)];
        let hand = [
            elbow[0] + tip * libm::cosf(q1 + q2),
            elbow[1] + tip * libm::sinf(q1 + q2),
        ];
        canvas.capsule([0.0, 0.0], elbow, 0.01, ROD);
        canvas.capsule(elbow, hand, 0.01, ROD);
        canvas.disc(hand, 0.015, BODY);
        canvas.disc([0.0, 0.0], 0.012, JOINT);
    }
}

/// Gymnasium's picture: the hill `0.45 sin(3x) + 0.55` over the track, the flag at the goal,
/// the car a disc on the surface.
impl Render for MountainCar {
    fn render(&self, frame: &mut Frame) {
        let height = |x: f32| 0.45 * libm::sinf(3.0 * x) + 0.55;
        let (lo, hi) = (MIN_POSITION as f32, MAX_POSITION as f32);
        let camera = Camera {
            centre: [(lo + hi) / 2.0, 0.55],
            half_width: 0.95,
        };
        let mut canvas = Canvas::new(frame, camera, SKY);
        // Vertical distance to the surface, over the steepest slope's secant (1.35 m/m),
        // is close to the true distance where the edge is drawn.
        canvas.shape([lo - 0.1, -0.5], [hi + 0.1, 1.1], FLOOR, |[x, y]| {
            (y - height(x)) / libm::sqrtf(1.0 + 1.35 * 1.35)
        });
        let goal = GOAL_POSITION as f32;
        let base = height(goal);
        canvas.capsule([goal, base], [goal, base + 0.15], 0.008, JOINT);
        canvas.rectangle([goal + 0.04, base + 0.13], [0.04, 0.02], TARGET);
        let x = self.state()[0] as f32;
        canvas.disc([x, height(x) + 0.05], 0.05, BODY);
    }
}

impl<P: Plant + Render> Render for Episode<P> {
    fn render(&self, frame: &mut Frame) {
        self.plant().render(frame);
    }
}

impl Render for AnyEnv {
    fn render(&self, frame: &mut Frame) {
        match self {
            AnyEnv::Pendulum(e) => e.render(frame),
            AnyEnv::MountainCar(e) => e.render(frame),
            AnyEnv::CartpoleSwingup(e) => e.render(frame),
            AnyEnv::Reacher(e) => e.render(frame),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Env, EnvId};
    use proptest::prelude::*;

    /// FNV-1a, 64 bits: a frame's fingerprint.
    fn fnv(bytes: &[u8]) -> u64 {
        bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
            (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
        })
    }

    fn frame_of(id: EnvId, state: &[f64]) -> Frame {
        let mut env = id.make();
        env.reset_to_state(state, &mut [0.0; crate::MAX_OBS_DIM][..id.spec().obs_dim])
            .unwrap();
        let mut frame = Frame::new();
        env.render(&mut frame);
        frame
    }

    /// The mean column and row of the pixels that are exactly `colour`.
    fn centroid(frame: &Frame, colour: Colour) -> Option<[f32; 2]> {
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
        for y in 0..SIDE {
            for x in 0..SIDE {
                if frame.pixel(x, y) == colour {
                    (sx, sy, n) = (sx + x as f32, sy + y as f32, n + 1.0);
                }
            }
        }
        (n > 0.0).then(|| [sx / n, sy / n])
    }

    #[test]
    fn the_pendulum_rod_points_where_theta_says() {
        // Up, a quarter turn anticlockwise (to the left), down, and in between.
        use core::f32::consts::{FRAC_PI_2, PI};
        for theta in [0.0f32, FRAC_PI_2, PI, -0.6] {
            let c = centroid(&frame_of(EnvId::Pendulum, &[theta as f64, 0.0]), ROD).unwrap();
            let (dx, dy) = (c[0] - 31.5, 31.5 - c[1]);
            let along = -libm::sinf(theta) * dx + libm::cosf(theta) * dy;
            let across = libm::cosf(theta) * dx + libm::sinf(theta) * dy;
            // The rod's middle is 0.5 m = 12.8 px out; the pivot hides its first pixels.
            assert!(
                (10.0..18.0).contains(&along) && across.abs() < 1.0,
                "{theta}: {c:?}"
            );
        }
    }

    #[test]
    fn the_cart_moves_with_x_at_the_cameras_scale() {
        let at = |x: f64| {
            centroid(&frame_of(EnvId::CartpoleSwingup, &[x, 0.0, 0.0, 0.0]), BODY).unwrap()
        };
        let (a, b) = (at(0.0), at(1.0));
        let pixels_per_metre = SIDE as f32 / (2.0 * 1.66);
        assert!((b[0] - a[0] - pixels_per_metre).abs() < 0.5, "{a:?} {b:?}");
        assert!((b[1] - a[1]).abs() < 0.1);
    }

    #[test]
    fn the_reacher_target_is_drawn_where_it_is() {
        let frame = frame_of(EnvId::Reacher, &[0.0, 0.0, 0.0, 0.0, -0.15, 0.1]);
        let c = centroid(&frame, TARGET).unwrap();
        // 0.5 m across 64 pixels: (-0.15, 0.1) is 19.2 px left of and 12.8 px above the centre.
        assert!(
            (c[0] - (31.5 - 19.2)).abs() < 0.6 && (c[1] - (31.5 - 12.8)).abs() < 0.6,
            "{c:?}"
        );
    }

    #[test]
    fn the_mountain_car_climbs_towards_the_flag() {
        let at = |x: f64| centroid(&frame_of(EnvId::MountainCar, &[x, 0.0]), BODY).unwrap();
        let (valley, slope) = (at(-0.5), at(0.3));
        assert!(
            slope[0] > valley[0] + 20.0 && slope[1] < valley[1] - 10.0,
            "{valley:?} {slope:?}"
        );
    }

    proptest! {
        #[test]
        fn any_state_renders_without_panicking(
            id in prop::sample::select(EnvId::ALL.to_vec()),
            state in prop::collection::vec(
                prop_oneof![any::<f64>(), -10.0..10.0f64, Just(f64::NAN), Just(f64::INFINITY)],
                6,
            ),
        ) {
            let mut env = id.make();
            let mut frame = Frame::new();
            match &mut env {
                AnyEnv::Pendulum(e) => { let mut p = e.plant().clone(); p.set_state(&state); p.render(&mut frame) }
                AnyEnv::MountainCar(e) => { let mut p = e.plant().clone(); p.set_state(&state); p.render(&mut frame) }
                AnyEnv::CartpoleSwingup(e) => { let mut p = e.plant().clone(); p.set_state(&state); p.render(&mut frame) }
                AnyEnv::Reacher(e) => { let mut p = e.plant().clone(); p.set_state(&state); p.render(&mut frame) }
            }
            env.render(&mut frame);
        }
    }

    #[test]
    fn frames_are_pinned() {
        // A change to any camera, shape or colour changes these; update them deliberately.
        let cases: [(EnvId, &[f64]); 4] = [
            (EnvId::Pendulum, &[0.7, 0.0]),
            (EnvId::CartpoleSwingup, &[0.5, 2.0, 0.0, 0.0]),
            (EnvId::Reacher, &[0.3, -1.2, 0.0, 0.0, 0.1, -0.05]),
            (EnvId::MountainCar, &[-0.5, 0.0]),
        ];
        let hashes = cases.map(|(id, state)| fnv(frame_of(id, state).rgb()));
        assert_eq!(
            hashes,
            [
                0x7eaf_0401_cb16_39fc,
                0x1e0f_5000_3d34_c96c,
                0x605e_f3c5_e3dc_9882,
                0x507b_4d63_f7f0_f2e3
            ]
        );
    }
}
