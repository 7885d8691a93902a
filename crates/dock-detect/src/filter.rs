//! The moving average of docking poses and the correction (contract §2).

use std::collections::VecDeque;

use crate::geometry::{circular_mean, pose, wrap_angle, yaw_of};
use crate::model::Pose;

/// Most detections a filter window may hold: the paper averages 5; at 40 scans/s, 1024 is
/// 25 s, longer than any sensible docking average, and bounds the filter's memory.
pub const MAX_FILTER_WINDOW: usize = 1024;

/// Moving average over the last `window` docking poses: arithmetic mean of x and y, circular
/// mean of yaw (so poses around ±180° average correctly).
#[derive(Clone, Debug, PartialEq)]
pub struct DockFilter {
    window: usize,
    poses: VecDeque<Pose>,
}

impl DockFilter {
    /// A filter over `window` detections (clamped to 1..=[`MAX_FILTER_WINDOW`]).
    pub fn new(window: usize) -> DockFilter {
        let window = window.clamp(1, MAX_FILTER_WINDOW);
        DockFilter {
            window,
            poses: VecDeque::with_capacity(window),
        }
    }

    /// Adds a detection and returns the filtered pose.
    pub fn push(&mut self, dock: Pose) -> Pose {
        if self.poses.len() == self.window {
            self.poses.pop_front();
        }
        self.poses.push_back(dock);
        self.mean().unwrap_or(dock)
    }

    /// The current filtered pose, `None` when empty.
    pub fn mean(&self) -> Option<Pose> {
        let n = self.poses.len();
        if n == 0 {
            return None;
        }
        let (sx, sy) = self.poses.iter().fold((0.0, 0.0), |(x, y), p| {
            (x + p.translation.x, y + p.translation.y)
        });
        // Yaws that cancel out (e.g. 0 and π) have no mean; the latest yaw stands then.
        let yaw = circular_mean(self.poses.iter().map(|p| (yaw_of(p), 1.0)))
            .unwrap_or_else(|| yaw_of(self.poses.back().expect("n > 0")));
        Some(pose(sx / n as f64, sy / n as f64, yaw))
    }

    /// Forgets all detections.
    pub fn reset(&mut self) {
        self.poses.clear();
    }

    /// Number of detections held.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether no detection is held.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// The window length.
    pub fn window(&self) -> usize {
        self.window
    }
}

/// What the vehicle must still move, in the docking pose's own axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Correction {
    /// Along the docking pose's x axis (m).
    pub dx: f64,
    /// Along its y axis (m).
    pub dy: f64,
    /// Rotation (rad, (−π, π]).
    pub dyaw: f64,
}

/// The correction for docking pose `dock` (in base_link): (dx, dy) = R(yaw)ᵀ (x, y),
/// dyaw = yaw wrapped to (−π, π]. A docked vehicle reads (0, 0, 0).
pub fn correction(dock: &Pose) -> Correction {
    let yaw = yaw_of(dock);
    let (s, c) = yaw.sin_cos();
    let (x, y) = (dock.translation.x, dock.translation.y);
    Correction {
        dx: c * x + s * y,
        dy: -s * x + c * y,
        dyaw: wrap_angle(yaw),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn correction_of_identity_is_zero_and_rotates_into_dock_axes() {
        let c = correction(&Pose::identity());
        assert_eq!((c.dx, c.dy, c.dyaw), (0.0, 0.0, 0.0));
        let c = correction(&pose(0.45, 0.0, 0.0));
        assert!((c.dx - 0.45).abs() < 1e-15 && c.dy.abs() < 1e-15);
        // Docking pose 1 m to the left, facing left: 1 m along its own -y... i.e. R(90°)ᵀ(0,1) = (1, 0).
        let c = correction(&pose(0.0, 1.0, PI / 2.0));
        assert!((c.dx - 1.0).abs() < 1e-12 && c.dy.abs() < 1e-12);
        assert!((c.dyaw - PI / 2.0).abs() < 1e-12);
        let c = correction(&pose(0.0, 0.0, -PI));
        assert_eq!(c.dyaw, PI);
    }

    #[test]
    fn filter_averages_over_the_window_with_circular_yaw() {
        let mut f = DockFilter::new(2);
        assert!(f.is_empty());
        f.push(pose(1.0, 0.0, PI - 0.1));
        let m = f.push(pose(3.0, 2.0, -PI + 0.1));
        assert!((m.translation.x - 2.0).abs() < 1e-12);
        assert!((m.translation.y - 1.0).abs() < 1e-12);
        assert!((yaw_of(&m).abs() - PI).abs() < 1e-12);
        let m = f.push(pose(5.0, 2.0, -PI + 0.1));
        assert_eq!(f.len(), 2);
        assert!((m.translation.x - 4.0).abs() < 1e-12);
        f.reset();
        assert_eq!(f.len(), 0);
        assert_eq!(DockFilter::new(0).window(), 1);
    }

    #[test]
    fn opposite_yaws_keep_the_latest() {
        let mut f = DockFilter::new(2);
        f.push(pose(0.0, 0.0, 0.0));
        let m = f.push(pose(0.0, 0.0, PI));
        assert!((yaw_of(&m) - PI).abs() < 1e-12);
    }
}
