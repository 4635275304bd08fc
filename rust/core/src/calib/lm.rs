//! Levenberg-Marquardt for small dense problems (a few to a few dozen unknowns, residuals in
//! the hundreds or thousands): forward-difference Jacobian, Marquardt's diagonal scaling,
//! Nielsen's damping update. Deterministic: no randomness, one thread.

use nalgebra::{DMatrix, DVector};

/// When to stop: the step is below `xtol` relative to the parameters, the cost falls by less
/// than `ftol` relative, the gradient's largest element is below `gtol`, or `max_iterations`.
#[derive(Clone, Copy, Debug)]
pub struct Options {
    pub max_iterations: usize,
    pub xtol: f64,
    pub ftol: f64,
    pub gtol: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options { max_iterations: 200, xtol: 1e-14, ftol: 1e-14, gtol: 1e-15 }
    }
}

/// The minimiser, its cost (half the sum of squared residuals) and the iterations taken.
#[derive(Clone, Debug)]
pub struct Solution {
    pub x: Vec<f64>,
    pub cost: f64,
    pub iterations: usize,
}

fn cost_of(r: &[f64]) -> f64 {
    0.5 * r.iter().map(|v| v * v).sum::<f64>()
}

/// Minimises the sum of squares of `residuals(x, out)` (`m` residuals) from `x0`.
pub fn minimise<F: Fn(&[f64], &mut [f64])>(residuals: F, x0: &[f64], m: usize, opts: Options) -> Solution {
    let n = x0.len();
    let mut x = x0.to_vec();
    let mut r = vec![0.0; m];
    residuals(&x, &mut r);
    let mut cost = cost_of(&r);
    let mut jac = DMatrix::<f64>::zeros(m, n);
    let mut trial = vec![0.0; m];
    let mut xt = vec![0.0; n];
    let jacobian = |x: &[f64], r: &[f64], jac: &mut DMatrix<f64>, xt: &mut Vec<f64>, trial: &mut Vec<f64>| {
        xt.copy_from_slice(x);
        for j in 0..n {
            let h = f64::EPSILON.sqrt() * x[j].abs().max(1.0);
            xt[j] = x[j] + h;
            let h = xt[j] - x[j]; // the step as represented
            residuals(xt, trial);
            for i in 0..m {
                jac[(i, j)] = (trial[i] - r[i]) / h;
            }
            xt[j] = x[j];
        }
    };
    jacobian(&x, &r, &mut jac, &mut xt, &mut trial);
    let mut a = jac.transpose() * &jac;
    let mut g = jac.transpose() * DVector::from_column_slice(&r);
    let mut scale: Vec<f64> = (0..n).map(|j| a[(j, j)].max(1e-30)).collect();
    let mut mu = 1e-3;
    let mut nu = 2.0;
    let mut iterations = 0;
    while iterations < opts.max_iterations {
        iterations += 1;
        if g.amax() <= opts.gtol {
            break;
        }
        let mut lhs = a.clone();
        for j in 0..n {
            lhs[(j, j)] += mu * scale[j];
        }
        let step = match lhs.cholesky() {
            Some(ch) => ch.solve(&(-&g)),
            None => {
                mu *= nu;
                nu *= 2.0;
                continue;
            }
        };
        let xnorm = x.iter().map(|v| v * v).sum::<f64>().sqrt();
        let snorm = step.norm();
        if snorm <= opts.xtol * (xnorm + opts.xtol) {
            break;
        }
        for j in 0..n {
            xt[j] = x[j] + step[j];
        }
        residuals(&xt, &mut trial);
        let new_cost = cost_of(&trial);
        // the decrease the linear model predicts: -(g.h + h.A.h / 2) = h.(mu D h - g) / 2
        let mut predicted = 0.0;
        for j in 0..n {
            predicted += step[j] * (mu * scale[j] * step[j] - g[j]);
        }
        predicted *= 0.5;
        let rho = if predicted > 0.0 { (cost - new_cost) / predicted } else { -1.0 };
        if rho > 0.0 && new_cost.is_finite() {
            let reduction = cost - new_cost;
            x.copy_from_slice(&xt);
            r.copy_from_slice(&trial);
            cost = new_cost;
            if reduction <= opts.ftol * cost.max(f64::MIN_POSITIVE) {
                break;
            }
            jacobian(&x, &r, &mut jac, &mut xt, &mut trial);
            a = jac.transpose() * &jac;
            g = jac.transpose() * DVector::from_column_slice(&r);
            for j in 0..n {
                scale[j] = scale[j].max(a[(j, j)]);
            }
            mu *= (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3));
            nu = 2.0;
        } else {
            mu *= nu;
            nu *= 2.0;
            if !mu.is_finite() {
                break;
            }
        }
    }
    Solution { x, cost, iterations }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_rosenbrocks_minimum() {
        let f = |x: &[f64], out: &mut [f64]| {
            out[0] = 10.0 * (x[1] - x[0] * x[0]);
            out[1] = 1.0 - x[0];
        };
        let s = minimise(f, &[-1.2, 1.0], 2, Options::default());
        assert!((s.x[0] - 1.0).abs() < 1e-8 && (s.x[1] - 1.0).abs() < 1e-8, "{:?}", s);
    }

    #[test]
    fn fits_an_exponential_to_noisy_data() {
        let t: Vec<f64> = (0..40).map(|i| i as f64 * 0.1).collect();
        let y: Vec<f64> = t
            .iter()
            .enumerate()
            .map(|(i, &ti)| 2.5 * (-1.3 * ti).exp() + 0.01 * ((i * 7919 % 13) as f64 - 6.0))
            .collect();
        let f = |x: &[f64], out: &mut [f64]| {
            for i in 0..t.len() {
                out[i] = x[0] * (-x[1] * t[i]).exp() - y[i];
            }
        };
        let s = minimise(f, &[1.0, 0.1], t.len(), Options::default());
        assert!((s.x[0] - 2.5).abs() < 0.05 && (s.x[1] - 1.3).abs() < 0.05, "{:?}", s);
        // the gradient vanishes at the answer
        let mut r = vec![0.0; t.len()];
        f(&s.x, &mut r);
        let g0: f64 = (0..t.len()).map(|i| r[i] * (-s.x[1] * t[i]).exp()).sum();
        assert!(g0.abs() < 1e-9);
    }
}
