//! Distribution-free statistics of campaign results: the median and the confidence interval of
//! the median by order statistics (thesis §5.2.2, Tables 7, 9, 10 and 12, Appendix B).
//!
//! The thesis reports "95 % confidence intervals around the median" of the absolute errors of
//! each test case. Errors are not normal (they are absolute values and often skewed), so the
//! interval is the distribution-free one of order statistics: with the sorted sample
//! `x_(1) ≤ … ≤ x_(n)`, the number of observations below the true median is binomial(n, ½), so
//!
//! ```text
//! P(x_(l) ≤ median ≤ x_(u)) ≥ P(l ≤ B ≤ u − 1) = 1 − 2 P(B ≤ l − 1),   B ~ binomial(n, ½),
//! ```
//!
//! for the symmetric choice `u = n + 1 − l`. The rule used here: `l` is the largest integer
//! `1 ≤ l ≤ ⌊(n+1)/2⌋` with `1 − 2 P(B ≤ l − 1) ≥ confidence`, so the interval is the shortest
//! symmetric one whose coverage is at least the confidence asked for. When even `l = 1`
//! (`[x_(1), x_(n)]`) covers less (n ≤ 5 at 95 %), the interval is `[x_(1), x_(n)]` and
//! [`MedianCi::coverage`] tells the coverage actually reached.
//!
//! The binomial probabilities are summed in log space (`ln C(n, k) − n ln 2`, with the binomial
//! coefficients built from sums of logarithms), so any sample size works without overflow.
//!
//! This module is deliberately not a general statistics library: no means, no standard
//! deviations, no parametric intervals. It does no I/O and cannot fail on finite input; NaNs are
//! the caller's to remove (they are sorted last by `total_cmp` and would skew the result).

/// The median of a sample and its confidence interval by order statistics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MedianCi {
    /// Number of observations.
    pub n: usize,
    /// The lower bound `x_(l)`, in the unit of the sample.
    pub lower: f64,
    /// The sample median (the mean of the two middle values when `n` is even).
    pub median: f64,
    /// The upper bound `x_(u)`, in the unit of the sample.
    pub upper: f64,
    /// Rank `l` of the lower bound, counted from 1.
    pub lower_rank: usize,
    /// Rank `u = n + 1 − l` of the upper bound, counted from 1.
    pub upper_rank: usize,
    /// The coverage `1 − 2 P(B ≤ l − 1)` of the interval, as a fraction.
    pub coverage: f64,
}

/// The median of `values` (NaN for an empty slice).
pub fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    median_of_sorted(&v)
}

fn median_of_sorted(v: &[f64]) -> f64 {
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// `ln k!` for `k = 0..=n`, by cumulative sums of logarithms.
fn ln_factorials(n: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(n + 1);
    let mut acc = 0.0;
    out.push(0.0);
    for k in 1..=n {
        acc += (k as f64).ln();
        out.push(acc);
    }
    out
}

/// `P(B ≤ k)` for `B ~ binomial(n, ½)`, for every `k = 0..=n`.
pub fn binomial_half_cdf(n: usize) -> Vec<f64> {
    let lf = ln_factorials(n);
    let ln2n = n as f64 * std::f64::consts::LN_2;
    let mut acc = 0.0;
    (0..=n)
        .map(|k| {
            acc += (lf[n] - lf[k] - lf[n - k] - ln2n).exp();
            acc.min(1.0)
        })
        .collect()
}

/// The ranks `(l, u)` and the coverage of the symmetric order-statistics interval for the median
/// of `n` observations at `confidence` (e.g. 0.95), by the rule in the module documentation.
/// Returns `None` for `n = 0`.
pub fn median_ci_ranks(n: usize, confidence: f64) -> Option<(usize, usize, f64)> {
    if n == 0 {
        return None;
    }
    let cdf = binomial_half_cdf(n);
    // Coverage of [x_(l), x_(n+1-l)] is 1 − 2 P(B ≤ l − 1); it falls as l grows.
    let coverage = |l: usize| 1.0 - 2.0 * cdf[l - 1];
    let mut best = 1;
    for l in 1..=n.div_ceil(2) {
        if coverage(l) >= confidence {
            best = l;
        } else {
            break;
        }
    }
    Some((best, n + 1 - best, coverage(best).max(0.0)))
}

/// The median of `values` and its `confidence` interval by order statistics; `None` when
/// `values` is empty.
pub fn median_ci(values: &[f64], confidence: f64) -> Option<MedianCi> {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let (l, u, coverage) = median_ci_ranks(v.len(), confidence)?;
    Some(MedianCi {
        n: v.len(),
        lower: v[l - 1],
        median: median_of_sorted(&v),
        upper: v[u - 1],
        lower_rank: l,
        upper_rank: u,
        coverage,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tiny unsigned big integer (base 2^32, little endian), enough for exact binomial sums.
    #[derive(Clone, Debug, PartialEq, Eq)]
    struct Big(Vec<u32>);

    impl Big {
        fn from_u64(v: u64) -> Self {
            let mut b = Big(vec![v as u32, (v >> 32) as u32]);
            b.trim();
            b
        }
        fn trim(&mut self) {
            while self.0.len() > 1 && self.0.last() == Some(&0) {
                self.0.pop();
            }
        }
        fn add(&self, o: &Big) -> Big {
            let n = self.0.len().max(o.0.len());
            let mut out = Vec::with_capacity(n + 1);
            let mut carry = 0u64;
            for i in 0..n {
                let s = u64::from(*self.0.get(i).unwrap_or(&0))
                    + u64::from(*o.0.get(i).unwrap_or(&0))
                    + carry;
                out.push(s as u32);
                carry = s >> 32;
            }
            out.push(carry as u32);
            let mut b = Big(out);
            b.trim();
            b
        }
        fn mul_small(&self, m: u32) -> Big {
            let mut out = Vec::with_capacity(self.0.len() + 1);
            let mut carry = 0u64;
            for d in &self.0 {
                let p = u64::from(*d) * u64::from(m) + carry;
                out.push(p as u32);
                carry = p >> 32;
            }
            out.push(carry as u32);
            let mut b = Big(out);
            b.trim();
            b
        }
        fn le(&self, o: &Big) -> bool {
            if self.0.len() != o.0.len() {
                return self.0.len() < o.0.len();
            }
            for i in (0..self.0.len()).rev() {
                if self.0[i] != o.0[i] {
                    return self.0[i] < o.0[i];
                }
            }
            true
        }
    }

    /// Row `n` of Pascal's triangle, exactly, by additions only.
    fn pascal_row(n: usize) -> Vec<Big> {
        let mut row = vec![Big::from_u64(1)];
        for _ in 0..n {
            let mut next = vec![Big::from_u64(1)];
            for w in row.windows(2) {
                next.push(w[0].add(&w[1]));
            }
            next.push(Big::from_u64(1));
            row = next;
        }
        row
    }

    /// The largest `l` with `1 − 2 S(l−1)/2^n ≥ 0.95`, i.e. `40 S(l−1) ≤ 2^n`, exactly.
    fn exact_lower_rank(n: usize) -> usize {
        let row = pascal_row(n);
        let total = row.iter().fold(Big::from_u64(0), |a, b| a.add(b));
        let mut cum = Big::from_u64(0);
        let mut best = 1;
        for l in 1..=n.div_ceil(2) {
            cum = cum.add(&row[l - 1]);
            if cum.mul_small(40).le(&total) {
                best = l;
            } else {
                break;
            }
        }
        best
    }

    #[test]
    fn ranks_match_an_exact_binomial_computation_for_250_and_20() {
        for n in [20usize, 250] {
            let (l, u, cov) = median_ci_ranks(n, 0.95).unwrap();
            let exact = exact_lower_rank(n);
            assert_eq!(l, exact, "n = {n}");
            assert_eq!(u, n + 1 - exact);
            assert!(cov >= 0.95, "coverage {cov}");
            // One rank further in would cover less than 95 %: the choice is the tightest.
            let cdf = binomial_half_cdf(n);
            assert!(1.0 - 2.0 * cdf[l] < 0.95);
        }
        // Known textbook values: n = 20 gives ranks 6 and 15 with coverage 0.9586.
        let (l, u, cov) = median_ci_ranks(20, 0.95).unwrap();
        assert_eq!((l, u), (6, 15));
        assert!((cov - 0.958_610_534_667_968_8).abs() < 1e-12, "{cov}");
    }

    #[test]
    fn coverage_matches_the_exact_sum_for_250() {
        // 1 − 2 S(l−1)/2^250, with the exact S turned into a float through its leading limbs.
        let n = 250;
        let (l, _, cov) = median_ci_ranks(n, 0.95).unwrap();
        let row = pascal_row(n);
        let to_f64 = |b: &Big| {
            b.0.iter()
                .rev()
                .fold(0.0, |a, d| a * 4_294_967_296.0 + *d as f64)
        };
        let s: f64 = row[..l].iter().map(to_f64).sum();
        let exact = 1.0 - 2.0 * s / 2f64.powi(250);
        assert!((cov - exact).abs() < 1e-12, "{cov} vs {exact}");
    }

    #[test]
    fn interval_reads_the_order_statistics() {
        // 20 values 1..=20 in scrambled order: ranks 6 and 15 give 6 and 15, median 10.5.
        let v: Vec<f64> = (0..20).map(|k| ((k * 7) % 20 + 1) as f64).collect();
        let ci = median_ci(&v, 0.95).unwrap();
        assert_eq!((ci.lower, ci.median, ci.upper), (6.0, 10.5, 15.0));
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert!(median(&[]).is_nan());
        assert!(median_ci(&[], 0.95).is_none());
    }

    #[test]
    fn tiny_samples_fall_back_to_the_range_with_the_coverage_reached() {
        let ci = median_ci(&[2.0, 1.0, 3.0], 0.95).unwrap();
        assert_eq!((ci.lower, ci.upper), (1.0, 3.0));
        // 1 − 2/8 = 0.75 for n = 3.
        assert!((ci.coverage - 0.75).abs() < 1e-15);
        let one = median_ci(&[4.0], 0.95).unwrap();
        assert_eq!((one.lower, one.median, one.upper), (4.0, 4.0, 4.0));
    }
}
