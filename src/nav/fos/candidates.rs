//! The candidate functions p_m(n) of a FOS search (spec §6.1) and how they are written.
//!
//! A candidate is a product of factors — delayed inputs x_i(n−l), delayed outputs y(n−k) —
//! up to a given order, or the constant (the empty product), or a stand-alone sinusoid or time
//! term. The set is generic so that the same search serves the thesis's NARX simulation
//! (Eq. 5.23), the `canav fos fit` command and the navigation error model (spec §6.5).

use std::fmt;

use serde::{Deserialize, Serialize};
use std::str::FromStr;

use super::FosError;

/// One factor of a candidate product.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Factor {
    /// Input channel `input` delayed by `lag` samples: x_input(n − lag).
    Input { input: usize, lag: usize },
    /// The output delayed by `lag` ≥ 1 samples: y(n − lag).
    Output { lag: usize },
    /// sin(ω·n), ω in radians per sample, n the absolute sample index.
    Sin { omega: f64 },
    /// cos(ω·n).
    Cos { omega: f64 },
    /// The sample index n itself (a drift-in-time term).
    Time,
}

impl Factor {
    fn lag(&self) -> usize {
        match *self {
            Factor::Input { lag, .. } | Factor::Output { lag } => lag,
            _ => 0,
        }
    }

    fn rank(&self) -> (u8, usize, usize) {
        match *self {
            Factor::Input { input, lag } => (0, input, lag),
            Factor::Output { lag } => (1, 0, lag),
            Factor::Sin { .. } => (2, 0, 0),
            Factor::Cos { .. } => (3, 0, 0),
            Factor::Time => (4, 0, 0),
        }
    }

    /// The factor's value at sample `n` (the caller guarantees n ≥ lag).
    #[inline]
    fn value(&self, inputs: &[&[f64]], output: &[f64], n: usize) -> f64 {
        match *self {
            Factor::Input { input, lag } => inputs[input][n - lag],
            Factor::Output { lag } => output[n - lag],
            Factor::Sin { omega } => (omega * n as f64).sin(),
            Factor::Cos { omega } => (omega * n as f64).cos(),
            Factor::Time => n as f64,
        }
    }
}

/// A candidate function p(n): the product of its factors; no factors is the constant 1.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Term {
    factors: Vec<Factor>,
}

impl Term {
    pub fn constant() -> Self {
        Term {
            factors: Vec::new(),
        }
    }

    /// A product of factors, stored in a canonical order (inputs by channel and lag, then
    /// outputs by lag) so that `x(n-1)*y(n-2)` and `y(n-2)*x(n-1)` are the same term.
    pub fn product(mut factors: Vec<Factor>) -> Self {
        factors.sort_by_key(Factor::rank);
        Term { factors }
    }

    pub fn factors(&self) -> &[Factor] {
        &self.factors
    }

    pub fn is_constant(&self) -> bool {
        self.factors.is_empty()
    }

    /// The largest delay the term reaches back.
    pub fn max_lag(&self) -> usize {
        self.factors.iter().map(Factor::lag).max().unwrap_or(0)
    }

    /// Whether the term needs past outputs (then free-run prediction feeds predictions back).
    pub fn uses_output(&self) -> bool {
        self.factors
            .iter()
            .any(|f| matches!(f, Factor::Output { .. }))
    }

    /// p(n). `n` must be ≥ [`Term::max_lag`] and inside every series.
    #[inline]
    pub fn value(&self, inputs: &[&[f64]], output: &[f64], n: usize) -> f64 {
        self.factors
            .iter()
            .fold(1.0, |acc, f| acc * f.value(inputs, output, n))
    }

    /// Writes the term with input names: a single input is `x`, several are `x1`, `x2`, ….
    pub fn display(&self, n_inputs: usize) -> TermDisplay<'_> {
        TermDisplay {
            term: self,
            n_inputs,
        }
    }
}

/// [`Term`] formatted as `x(n-1)*y(n-2)`, `x(n-1)^2`, `1`.
pub struct TermDisplay<'a> {
    term: &'a Term,
    n_inputs: usize,
}

fn write_factor(f: &Factor, n_inputs: usize, out: &mut fmt::Formatter<'_>) -> fmt::Result {
    let lagged = |out: &mut fmt::Formatter<'_>, name: &str, lag: usize| {
        if lag == 0 {
            write!(out, "{name}(n)")
        } else {
            write!(out, "{name}(n-{lag})")
        }
    };
    match *f {
        Factor::Input { lag, .. } if n_inputs <= 1 => lagged(out, "x", lag),
        Factor::Input { input, lag } => lagged(out, &format!("x{}", input + 1), lag),
        Factor::Output { lag } => lagged(out, "y", lag),
        Factor::Sin { omega } => write!(out, "sin({omega}*n)"),
        Factor::Cos { omega } => write!(out, "cos({omega}*n)"),
        Factor::Time => write!(out, "n"),
    }
}

impl fmt::Display for TermDisplay<'_> {
    fn fmt(&self, out: &mut fmt::Formatter<'_>) -> fmt::Result {
        let fs = &self.term.factors;
        if fs.is_empty() {
            return write!(out, "1");
        }
        let mut i = 0;
        while i < fs.len() {
            if i > 0 {
                write!(out, "*")?;
            }
            let mut power = 1;
            while i + power < fs.len() && fs[i + power] == fs[i] {
                power += 1;
            }
            write_factor(&fs[i], self.n_inputs, out)?;
            if power > 1 {
                write!(out, "^{power}")?;
            }
            i += power;
        }
        Ok(())
    }
}

impl FromStr for Term {
    type Err = FosError;

    /// Parses the notation of [`TermDisplay`] (`x`, `x1`.., `y`, `*`, `^p`, `1`).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || FosError::BadTerm(s.to_string());
        let s_trim = s.trim();
        if s_trim == "1" {
            return Ok(Term::constant());
        }
        let mut factors = Vec::new();
        for part in s_trim.split('*') {
            let part = part.trim();
            let (base, power) = match part.split_once('^') {
                Some((b, p)) => (b.trim(), p.trim().parse::<usize>().map_err(|_| bad())?),
                None => (part, 1),
            };
            if power == 0 {
                return Err(bad());
            }
            let factor = if base == "n" {
                Factor::Time
            } else if let Some(arg) = base
                .strip_prefix("sin(")
                .and_then(|r| r.strip_suffix("*n)"))
            {
                Factor::Sin {
                    omega: arg.parse().map_err(|_| bad())?,
                }
            } else if let Some(arg) = base
                .strip_prefix("cos(")
                .and_then(|r| r.strip_suffix("*n)"))
            {
                Factor::Cos {
                    omega: arg.parse().map_err(|_| bad())?,
                }
            } else {
                let (name, arg) = base.split_once('(').ok_or_else(bad)?;
                let arg = arg.strip_suffix(')').ok_or_else(bad)?;
                let lag = match arg.strip_prefix("n-") {
                    Some(l) => l.parse::<usize>().map_err(|_| bad())?,
                    None if arg == "n" => 0,
                    None => return Err(bad()),
                };
                match name {
                    "y" if lag >= 1 => Factor::Output { lag },
                    "x" => Factor::Input { input: 0, lag },
                    _ => {
                        let idx: usize = name
                            .strip_prefix('x')
                            .and_then(|i| i.parse().ok())
                            .filter(|&i| i >= 1)
                            .ok_or_else(bad)?;
                        Factor::Input {
                            input: idx - 1,
                            lag,
                        }
                    }
                }
            };
            factors.extend(std::iter::repeat_n(factor, power));
        }
        Ok(Term::product(factors))
    }
}

/// Which candidates to generate (spec §6.1/§6.4): the constant, every delayed input and output,
/// and all their products up to `max_order` (with repetition, so squares are included), plus
/// optional sinusoids and a time term.
#[derive(Debug, Clone, PartialEq)]
pub struct CandidateSpec {
    /// Number of input channels x_1..x_n.
    pub n_inputs: usize,
    /// Smallest input delay (0 lets x(n) enter, 1 is the usual strictly causal NARX).
    pub min_lag_in: usize,
    /// Largest input delay l.
    pub max_lag_in: usize,
    /// Largest output delay k (output delays start at 1; 0 disables output terms).
    pub max_lag_out: usize,
    /// Largest product order (1 = linear terms only).
    pub max_order: usize,
    /// Include the constant term.
    pub constant: bool,
    /// Frequencies (rad/sample) for sin/cos candidate pairs.
    pub sinusoids_rad_per_sample: Vec<f64>,
    /// Include the sample index n as a candidate.
    pub time_term: bool,
}

impl CandidateSpec {
    /// The NARX set of the thesis's simulation: one input, delays x(n−1..l), y(n−1..k),
    /// products up to `order`, and the constant.
    pub fn narx(max_lag_in: usize, max_lag_out: usize, max_order: usize) -> Self {
        CandidateSpec {
            n_inputs: 1,
            min_lag_in: 1,
            max_lag_in,
            max_lag_out,
            max_order,
            constant: true,
            sinusoids_rad_per_sample: Vec::new(),
            time_term: false,
        }
    }

    /// The delayed factors in generation order: outputs y(n−1..k), then inputs by channel and
    /// delay.
    fn base_factors(&self) -> Vec<Factor> {
        let mut v: Vec<Factor> = (1..=self.max_lag_out)
            .map(|lag| Factor::Output { lag })
            .collect();
        for input in 0..self.n_inputs {
            for lag in self.min_lag_in..=self.max_lag_in {
                v.push(Factor::Input { input, lag });
            }
        }
        v
    }

    /// Every candidate term, constant first, then by increasing order; within an order,
    /// combinations with repetition in lexicographic order of the base factors.
    pub fn terms(&self) -> Vec<Term> {
        let base = self.base_factors();
        let mut out = Vec::new();
        if self.constant {
            out.push(Term::constant());
        }
        for order in 1..=self.max_order {
            let mut idx = vec![0usize; order];
            if base.is_empty() {
                break;
            }
            loop {
                out.push(Term::product(idx.iter().map(|&i| base[i]).collect()));
                // Next non-decreasing index tuple.
                let mut pos = order;
                loop {
                    if pos == 0 {
                        break;
                    }
                    pos -= 1;
                    if idx[pos] + 1 < base.len() {
                        idx[pos] += 1;
                        let v = idx[pos];
                        for j in idx.iter_mut().skip(pos + 1) {
                            *j = v;
                        }
                        pos = usize::MAX;
                        break;
                    }
                }
                if pos != usize::MAX {
                    break;
                }
            }
        }
        for &omega in &self.sinusoids_rad_per_sample {
            out.push(Term::product(vec![Factor::Sin { omega }]));
            out.push(Term::product(vec![Factor::Cos { omega }]));
        }
        if self.time_term {
            out.push(Term::product(vec![Factor::Time]));
        }
        out
    }

    /// The largest delay any candidate uses: N0, the first sample of a record.
    pub fn max_lag(&self) -> usize {
        let in_lag = if self.n_inputs > 0 {
            self.max_lag_in
        } else {
            0
        };
        in_lag.max(self.max_lag_out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn binom(n: usize, k: usize) -> usize {
        (0..k).fold(1, |acc, i| acc * (n - i) / (i + 1))
    }

    #[test]
    fn second_order_narx_set_has_the_combinations_with_repetition() {
        // 3 x-delays + 4 y-delays = 7 base factors: 1 + 7 + C(8,2) = 36 candidates.
        let terms = CandidateSpec::narx(3, 4, 2).terms();
        assert_eq!(terms.len(), 1 + 7 + binom(8, 2));
        for (i, a) in terms.iter().enumerate() {
            for b in &terms[i + 1..] {
                assert_ne!(a, b, "duplicate candidate");
            }
        }
        let third = CandidateSpec::narx(2, 2, 3).terms();
        assert_eq!(third.len(), 1 + 4 + binom(5, 2) + binom(6, 3));
    }

    #[test]
    fn terms_print_and_parse_back() {
        for t in CandidateSpec::narx(2, 2, 2).terms() {
            let s = t.display(1).to_string();
            assert_eq!(s.parse::<Term>().unwrap(), t, "{s}");
        }
        let t: Term = "y(n-2)*x(n-1)".parse().unwrap();
        assert_eq!(t.display(1).to_string(), "x(n-1)*y(n-2)");
        assert_eq!("x(n-1)^2".parse::<Term>().unwrap().factors().len(), 2);
        assert_eq!(
            "x2(n)*x1(n-3)"
                .parse::<Term>()
                .unwrap()
                .display(2)
                .to_string(),
            "x1(n-3)*x2(n)"
        );
        assert!("y(n)".parse::<Term>().is_err());
        assert!("z(n-1)".parse::<Term>().is_err());
        assert!("x(n-1)^0".parse::<Term>().is_err());
    }

    #[test]
    fn term_values_are_products_of_delayed_samples() {
        let x = [1.0, 2.0, 3.0, 4.0];
        let y = [10.0, 20.0, 30.0, 40.0];
        let t: Term = "x(n-1)*y(n-2)".parse().unwrap();
        assert_eq!(t.value(&[&x], &y, 3), 3.0 * 20.0);
        let sq: Term = "x(n-1)^2".parse().unwrap();
        assert_eq!(sq.value(&[&x], &y, 2), 4.0);
        assert_eq!(Term::constant().value(&[&x], &y, 0), 1.0);
        assert_eq!(t.max_lag(), 2);
    }
}
