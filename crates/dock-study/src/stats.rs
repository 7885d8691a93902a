//! Running statistics: Welford's mean and variance, and the pooled within-group variance.

/// Mean and variance of a stream of numbers (Welford; stable for small spreads about large
/// means).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Running {
    n: u64,
    mean: f64,
    m2: f64,
}

impl Running {
    /// Adds one value.
    pub fn push(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
    }

    /// Number of values.
    pub fn count(&self) -> u64 {
        self.n
    }

    /// The mean, `None` without values.
    pub fn mean(&self) -> Option<f64> {
        (self.n > 0).then_some(self.mean)
    }

    /// The sample variance (n − 1), `None` for fewer than two values.
    pub fn variance(&self) -> Option<f64> {
        (self.n > 1).then(|| self.m2 / (self.n - 1) as f64)
    }
}

/// Variance pooled over groups, each about its own mean: Σ (n_g − 1)·s_g² / Σ (n_g − 1).
/// Used for σ within runs at one pose, so that the beam-sampling bias that differs from pose
/// to pose does not count as noise.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pooled {
    ss: f64,
    dof: u64,
    all: Running,
}

impl Pooled {
    /// Adds a finished group.
    pub fn add_group(&mut self, g: &Running) {
        if let Some(v) = g.variance() {
            self.ss += v * (g.count() - 1) as f64;
            self.dof += g.count() - 1;
        }
    }

    /// Adds a value to the overall mean (call alongside the group's `push`).
    pub fn push_value(&mut self, x: f64) {
        self.all.push(x);
    }

    /// The pooled standard deviation, `None` without two values in some group.
    pub fn sigma(&self) -> Option<f64> {
        (self.dof > 0).then(|| (self.ss / self.dof as f64).sqrt())
    }

    /// The overall mean (the bias, for errors).
    pub fn mean(&self) -> Option<f64> {
        self.all.mean()
    }

    /// Values in all groups.
    pub fn count(&self) -> u64 {
        self.all.count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn welford_matches_the_two_pass_formula() {
        let xs = [1e6 + 1.0, 1e6 + 2.0, 1e6 + 4.0, 1e6 + 7.0];
        let mut r = Running::default();
        xs.iter().for_each(|x| r.push(*x));
        let mean = xs.iter().sum::<f64>() / 4.0;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 3.0;
        assert!((r.mean().unwrap() - mean).abs() < 1e-9);
        assert!((r.variance().unwrap() - var).abs() < 1e-9);
        assert_eq!(Running::default().variance(), None);
    }

    #[test]
    fn pooling_ignores_differences_between_group_means() {
        let mut p = Pooled::default();
        for offset in [0.0, 100.0] {
            let mut g = Running::default();
            for x in [1.0, 3.0] {
                g.push(x + offset);
                p.push_value(x + offset);
            }
            p.add_group(&g);
        }
        assert!((p.sigma().unwrap() - 2f64.sqrt()).abs() < 1e-12);
        assert!((p.mean().unwrap() - 52.0).abs() < 1e-12);
        assert_eq!(p.count(), 4);
    }
}
