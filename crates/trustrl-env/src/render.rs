//! RGB frames of the classic-control environments (Gymnasium's `render_mode="rgb_array"`).
//!
//! [`classic`] draws CartPole, Pendulum, MountainCar (both), and Acrobot from an environment's
//! state and physical parameters with the geometry, sizes and colours of Gymnasium 1.4.0's
//! `render()` (`cartpole.py`, `pendulum.py`, `mountain_car.py`, `acrobot.py`), into a [`Frame`]
//! (height × width × 3 bytes, row 0 at the top). It is drawn here by a small rasterizer, not by
//! pygame, so frames are not pixel-identical to Gymnasium's: shapes are not anti-aliased, and
//! Pendulum's torque arrow is left out. They are meant for videos and for looking at a policy.

/// An RGB image: `rgb[(y * width + x) * 3 + c]`, row 0 at the top.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

type Rgb = [u8; 3];
const WHITE: Rgb = [255, 255, 255];
const BLACK: Rgb = [0, 0, 0];

/// A canvas in Gymnasium's drawing coordinates: `y` up from the bottom row (pygame draws with `y`
/// down and Gymnasium flips the surface afterwards).
struct Canvas(Frame);

impl Canvas {
    fn new(width: usize, height: usize) -> Self {
        Canvas(Frame { width, height, rgb: WHITE.repeat(width * height) })
    }

    fn put(&mut self, x: i64, y: i64, c: Rgb) {
        let (w, h) = (self.0.width as i64, self.0.height as i64);
        if (0..w).contains(&x) && (0..h).contains(&y) {
            let i = (((h - 1 - y) * w + x) * 3) as usize;
            self.0.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    /// Fills a polygon (even-odd rule, pixel centres).
    fn polygon(&mut self, pts: &[(f64, f64)], c: Rgb) {
        let lo = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min).floor().max(0.0) as i64;
        let hi = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max).ceil().min(self.0.height as f64) as i64;
        let mut xs = Vec::new();
        for y in lo..hi {
            let yc = y as f64 + 0.5;
            xs.clear();
            for (i, &(x0, y0)) in pts.iter().enumerate() {
                let (x1, y1) = pts[(i + 1) % pts.len()];
                if (y0 <= yc) != (y1 <= yc) {
                    xs.push(x0 + (yc - y0) / (y1 - y0) * (x1 - x0));
                }
            }
            xs.sort_by(f64::total_cmp);
            for pair in xs.chunks_exact(2) {
                let (a, b) = ((pair[0] - 0.5).ceil() as i64, (pair[1] - 0.5).floor() as i64);
                for x in a.max(0)..=b.min(self.0.width as i64 - 1) {
                    self.put(x, y, c);
                }
            }
        }
    }

    fn circle(&mut self, (cx, cy): (f64, f64), r: f64, c: Rgb) {
        for y in (cy - r).floor() as i64..=(cy + r).ceil() as i64 {
            for x in (cx - r).floor() as i64..=(cx + r).ceil() as i64 {
                let (dx, dy) = (x as f64 + 0.5 - cx, y as f64 + 0.5 - cy);
                if dx * dx + dy * dy <= r * r {
                    self.put(x, y, c);
                }
            }
        }
    }

    /// A segment `width` pixels wide.
    fn line(&mut self, a: (f64, f64), b: (f64, f64), width: f64, c: Rgb) {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let len = (dx * dx + dy * dy).sqrt().max(1e-9);
        let (nx, ny) = (-dy / len * width / 2.0, dx / len * width / 2.0);
        self.polygon(&[(a.0 + nx, a.1 + ny), (b.0 + nx, b.1 + ny), (b.0 - nx, b.1 - ny), (a.0 - nx, a.1 - ny)], c);
    }
}

/// `p` rotated by `angle` radians (counter-clockwise) and moved by `to`.
fn place(p: (f64, f64), angle: f64, to: (f64, f64)) -> (f64, f64) {
    let (s, c) = angle.sin_cos();
    (p.0 * c - p.1 * s + to.0, p.0 * s + p.1 * c + to.1)
}

/// A rectangle from `(l, b)` to `(r, t)` rotated by `angle` and moved by `to`.
fn rect(l: f64, b: f64, r: f64, t: f64, angle: f64, to: (f64, f64)) -> Vec<(f64, f64)> {
    [(l, b), (l, t), (r, t), (r, b)].iter().map(|&p| place(p, angle, to)).collect()
}

/// The environments [`classic`] draws.
pub const CLASSIC: [&str; 5] =
    ["CartPole-v1", "Pendulum-v1", "MountainCar-v0", "MountainCarContinuous-v0", "Acrobot-v1"];

/// The frame of environment `id` (a registered classic-control id) in `state` (the environment's
/// [`crate::DynEnv::state`]) with physical parameters `param(name)`; `None` for other
/// environments or a state of the wrong length.
pub fn classic(id: &str, state: &[f64], param: impl Fn(&str) -> Option<f64>) -> Option<Frame> {
    let p = |name: &str, default: f64| param(name).unwrap_or(default);
    match (id, state) {
        ("CartPole-v1", &[x, _, theta, _]) => {
            let w = 600.0;
            let scale = w / (2.4 * 2.0);
            let (polewidth, polelen) = (10.0, scale * 2.0 * p("length", 0.5));
            let (cartwidth, cartheight) = (50.0, 30.0);
            let mut c = Canvas::new(600, 400);
            let (cartx, carty) = (x * scale + w / 2.0, 100.0);
            let (l, r, t, b) = (-cartwidth / 2.0, cartwidth / 2.0, cartheight / 2.0, -cartheight / 2.0);
            c.polygon(&rect(l, b, r, t, 0.0, (cartx, carty)), BLACK);
            let axle = (cartx, carty + cartheight / 4.0);
            let (l, r, t, b) = (-polewidth / 2.0, polewidth / 2.0, polelen - polewidth / 2.0, -polewidth / 2.0);
            c.polygon(&rect(l, b, r, t, -theta, axle), [202, 152, 101]);
            c.circle(axle, polewidth / 2.0, [129, 132, 203]);
            c.line((0.0, carty), (w, carty), 1.0, BLACK);
            Some(c.0)
        }
        ("Pendulum-v1", &[theta, _]) => {
            let size = 500.0;
            let scale = size / (2.2 * 2.0);
            let offset = (size / 2.0, size / 2.0);
            let (rod_length, rod_width) = (scale, 0.2 * scale);
            let mut c = Canvas::new(500, 500);
            let (l, r, t, b) = (0.0, rod_length, rod_width / 2.0, -rod_width / 2.0);
            let angle = theta + std::f64::consts::FRAC_PI_2;
            c.polygon(&rect(l, b, r, t, angle, offset), [204, 77, 77]);
            c.circle(offset, rod_width / 2.0, [204, 77, 77]);
            c.circle(place((rod_length, 0.0), angle, offset), rod_width / 2.0, [204, 77, 77]);
            c.circle(offset, 0.05 * scale, BLACK);
            Some(c.0)
        }
        ("MountainCar-v0" | "MountainCarContinuous-v0", &[pos, _]) => {
            let (min_position, max_position, goal) = (-1.2, 0.6, if id == "MountainCar-v0" { 0.5 } else { 0.45 });
            let height = |x: f64| (3.0 * x).sin() * 0.45 + 0.55;
            let w = 600.0;
            let scale = w / (max_position - min_position);
            let (carwidth, carheight, clearance) = (40.0, 20.0, 10.0);
            let mut c = Canvas::new(600, 400);
            let pts: Vec<(f64, f64)> = (0..100)
                .map(|i| {
                    let x = min_position + (max_position - min_position) * i as f64 / 99.0;
                    ((x - min_position) * scale, height(x) * scale)
                })
                .collect();
            for seg in pts.windows(2) {
                c.line(seg[0], seg[1], 1.5, BLACK);
            }
            let to = ((pos - min_position) * scale, clearance + height(pos) * scale);
            let angle = (3.0 * pos).cos();
            c.polygon(&rect(-carwidth / 2.0, 0.0, carwidth / 2.0, carheight, angle, to), BLACK);
            for wx in [carwidth / 4.0, -carwidth / 4.0] {
                c.circle(place((wx, 0.0), angle, to), carheight / 2.5, [128, 128, 128]);
            }
            let flagx = (goal - min_position) * scale;
            let flagy1 = height(goal) * scale;
            let flagy2 = flagy1 + 50.0;
            c.line((flagx, flagy1), (flagx, flagy2), 1.0, BLACK);
            c.polygon(&[(flagx, flagy2), (flagx, flagy2 - 10.0), (flagx + 25.0, flagy2 - 5.0)], [204, 204, 0]);
            Some(c.0)
        }
        ("Acrobot-v1", &[s0, s1, _, _]) => {
            let (l1, l2) = (p("link_length_1", 1.0), p("link_length_2", 1.0));
            let size = 500.0;
            let bound = l1 + l2 + 0.2;
            let scale = size / (bound * 2.0);
            let offset = size / 2.0;
            let mut c = Canvas::new(500, 500);
            // Gymnasium's p1 with (x, y) swapped: angles are measured from straight down.
            let p1 = (l1 * s0.sin() * scale + offset, -l1 * s0.cos() * scale + offset);
            c.line((-2.2 * scale + offset, scale + offset), (2.2 * scale + offset, scale + offset), 1.0, BLACK);
            let thetas = [s0 - std::f64::consts::FRAC_PI_2, s0 + s1 - std::f64::consts::FRAC_PI_2];
            for ((from, th), llen) in [(offset, offset), p1].into_iter().zip(thetas).zip([l1, l2]) {
                let (l, r, t, b) = (0.0, llen * scale, 0.1 * scale, -0.1 * scale);
                c.polygon(&rect(l, b, r, t, th, from), [0, 204, 204]);
                c.circle(from, 0.1 * scale, [204, 204, 0]);
            }
            Some(c.0)
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pixel(f: &Frame, x: usize, y_from_bottom: usize) -> [u8; 3] {
        let i = ((f.height - 1 - y_from_bottom) * f.width + x) * 3;
        [f.rgb[i], f.rgb[i + 1], f.rgb[i + 2]]
    }

    #[test]
    fn cartpole_draws_the_cart_where_it_is_and_the_pole_as_it_leans() {
        let f = classic("CartPole-v1", &[0.0, 0.0, 0.0, 0.0], |_| None).expect("a frame");
        assert_eq!((f.width, f.height, f.rgb.len()), (600, 400, 600 * 400 * 3));
        assert_eq!(pixel(&f, 300, 100), BLACK, "the cart at the centre");
        assert_eq!(pixel(&f, 300, 200), [202, 152, 101], "the upright pole above it");
        assert_eq!(pixel(&f, 10, 300), WHITE);
        // Cart moved 1 m right (scale 125 px/m), pole leaning right by 0.5 rad.
        let g = classic("CartPole-v1", &[1.0, 0.0, 0.5, 0.0], |_| None).expect("a frame");
        assert_eq!(pixel(&g, 425, 100), BLACK);
        assert_eq!(pixel(&g, 300, 100), WHITE);
        let tip = place((0.0, 100.0), -0.5, (425.0, 107.5));
        assert_eq!(pixel(&g, tip.0 as usize, tip.1 as usize), [202, 152, 101]);
        // A longer pole reaches higher.
        let long = classic("CartPole-v1", &[0.0; 4], |n| (n == "length").then_some(1.0)).expect("a frame");
        assert_eq!(pixel(&long, 300, 300), [202, 152, 101]);
        assert_eq!(pixel(&f, 300, 300), WHITE);
    }

    #[test]
    fn every_classic_environment_draws_and_others_do_not() {
        for (id, state) in [
            ("Pendulum-v1", vec![0.3, 0.0]),
            ("MountainCar-v0", vec![-0.5, 0.0]),
            ("MountainCarContinuous-v0", vec![0.2, 0.0]),
            ("Acrobot-v1", vec![0.1, 0.2, 0.0, 0.0]),
        ] {
            assert!(CLASSIC.contains(&id));
            let f = classic(id, &state, |_| None).unwrap_or_else(|| panic!("{id}"));
            assert_eq!(f.rgb.len(), f.width * f.height * 3);
            assert!(f.rgb.iter().any(|&b| b != 255), "{id}: something is drawn");
        }
        assert!(classic("Taxi-v3", &[1.0], |_| None).is_none());
        assert!(classic("CartPole-v1", &[0.0], |_| None).is_none(), "a state of the wrong length");
        // Pendulum upright (θ = 0): the rod points up from the centre.
        let f = classic("Pendulum-v1", &[0.0, 0.0], |_| None).expect("a frame");
        assert_eq!(pixel(&f, 250, 320), [204, 77, 77]);
        assert_eq!(pixel(&f, 250, 180), WHITE);
    }
}
