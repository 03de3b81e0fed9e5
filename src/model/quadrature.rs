//! Gauss–Legendre nodes and weights (MODEL.md §4.6–4.7 use 12 points).
//!
//! Computed once by Newton iteration on the Legendre recurrence rather than
//! typed in from a table, so there are no transcription errors to hunt.

/// Nodes and weights on [−1, 1].
#[derive(Debug, Clone, Copy)]
pub struct GaussLegendre<const N: usize> {
    pub nodes: [f64; N],
    pub weights: [f64; N],
}

impl<const N: usize> GaussLegendre<N> {
    pub fn new() -> Self {
        let mut nodes = [0.0; N];
        let mut weights = [0.0; N];
        let n = N as f64;
        for i in 0..N {
            // Tricomi's initial guess, then Newton on P_N.
            let mut x = libm::cos(std::f64::consts::PI * (i as f64 + 0.75) / (n + 0.5));
            let mut dp = 1.0;
            for _ in 0..100 {
                let (p, d) = legendre(N, x);
                dp = d;
                let dx = p / d;
                x -= dx;
                if dx.abs() < 1e-16 {
                    break;
                }
            }
            let (_, d) = legendre(N, x);
            dp = if d != 0.0 { d } else { dp };
            nodes[N - 1 - i] = x;
            weights[N - 1 - i] = 2.0 / ((1.0 - x * x) * dp * dp);
        }
        Self { nodes, weights }
    }

    /// `∫_a^b f(x) dx`.
    #[inline]
    pub fn integrate(&self, a: f64, b: f64, mut f: impl FnMut(f64) -> f64) -> f64 {
        let h = 0.5 * (b - a);
        let m = 0.5 * (a + b);
        let mut acc = 0.0;
        for k in 0..N {
            acc += self.weights[k] * f(m + h * self.nodes[k]);
        }
        acc * h
    }
}

impl<const N: usize> Default for GaussLegendre<N> {
    fn default() -> Self {
        Self::new()
    }
}

/// `(P_n(x), P_n'(x))`.
fn legendre(n: usize, x: f64) -> (f64, f64) {
    let (mut p0, mut p1) = (1.0, x);
    for k in 2..=n {
        let k = k as f64;
        let p2 = ((2.0 * k - 1.0) * x * p1 - (k - 1.0) * p0) / k;
        p0 = p1;
        p1 = p2;
    }
    let d = n as f64 * (x * p1 - p0) / (x * x - 1.0);
    (p1, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn twelve_points_are_exact_to_degree_23() {
        let g = GaussLegendre::<12>::new();
        assert!((g.weights.iter().sum::<f64>() - 2.0).abs() < 1e-14);
        for p in 0..=23 {
            let exact = if p % 2 == 1 { 0.0 } else { 2.0 / (p as f64 + 1.0) };
            let got = g.integrate(-1.0, 1.0, |x| x.powi(p));
            assert!((got - exact).abs() < 1e-13, "x^{p}: {got} vs {exact}");
        }
        // Degree 24 is not exact: the rule really has 12 points.
        assert!((g.integrate(-1.0, 1.0, |x| x.powi(24)) - 2.0 / 25.0).abs() > 1e-8);
        // Known value of the outermost node.
        assert!((g.nodes[11] - 0.981_560_634_246_719_3).abs() < 1e-14);
    }
}
