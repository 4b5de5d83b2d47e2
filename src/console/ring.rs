//! The acceleration trace: a fixed-capacity [`Ring`] of samples and the min/max decimation
//! [`minmax`] that reduces it to what the pixels can show (guide §3.1). Pure.

/// A fixed-capacity ring of samples: allocated once, the oldest sample is overwritten.
#[derive(Debug, Clone, PartialEq)]
pub struct Ring {
    buf: Vec<f64>,
    head: usize,
    len: usize,
}

impl Ring {
    pub fn new(capacity: usize) -> Self {
        Ring {
            buf: vec![0.0; capacity.max(1)],
            head: 0,
            len: 0,
        }
    }

    pub fn push(&mut self, x: f64) {
        let cap = self.buf.len();
        self.buf[(self.head + self.len) % cap] = x;
        if self.len < cap {
            self.len += 1;
        } else {
            self.head = (self.head + 1) % cap;
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The samples, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = f64> + '_ {
        let cap = self.buf.len();
        (0..self.len).map(move |i| self.buf[(self.head + i) % cap])
    }
}

/// Min/max per bucket (guide §3.1): a short spike survives the decimation.
pub fn minmax(samples: &[f64], buckets: usize) -> Vec<(f64, f64)> {
    if samples.is_empty() || buckets == 0 {
        return vec![];
    }
    let per = samples.len().div_ceil(buckets);
    samples
        .chunks(per)
        .enumerate()
        .flat_map(|(i, c)| {
            let lo = c.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = c.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            [(i as f64, lo), (i as f64, hi)]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ring_keeps_the_newest_and_minmax_keeps_a_spike() {
        let mut r = Ring::new(4);
        for i in 0..6 {
            r.push(i as f64);
        }
        assert_eq!(r.iter().collect::<Vec<_>>(), vec![2.0, 3.0, 4.0, 5.0]);
        let mut s = vec![0.0; 1000];
        s[537] = 9.0;
        let mm = minmax(&s, 10);
        assert_eq!(mm.len(), 20);
        assert!(mm.iter().any(|&(_, hi)| hi == 9.0));
    }
}
