//! A threshold crossed with debounce and hysteresis: one noisy sample neither raises nor clears
//! an alert. Raised after `debounce` consecutive samples below the threshold; cleared after as
//! many at or above the threshold plus the hysteresis.

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BandRule {
    pub debounce: u32,
    pub hysteresis: f64,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Band {
    active: bool,
    run: u32,
}

impl Band {
    pub fn is_active(&self) -> bool {
        self.active
    }

    /// One sample's `value` against `threshold`; `true` when this sample raises the alert.
    pub fn update(&mut self, value: f64, threshold: f64, rule: BandRule) -> bool {
        if !value.is_finite() || !threshold.is_finite() {
            return false;
        }
        let toward = if self.active {
            value >= threshold + rule.hysteresis
        } else {
            value < threshold
        };
        if !toward {
            self.run = 0;
            return false;
        }
        self.run += 1;
        if self.run < rule.debounce.max(1) {
            return false;
        }
        self.run = 0;
        self.active = !self.active;
        self.active
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_noisy_sample_neither_raises_nor_clears() {
        let rule = BandRule {
            debounce: 2,
            hysteresis: 0.2,
        };
        let mut b = Band::default();
        let raised: Vec<bool> = [3.5, 2.9, 3.5, 2.9, 2.8, 2.7, 3.1, 3.3, 2.9, 3.25, 3.3]
            .iter()
            .map(|&v| b.update(v, 3.0, rule))
            .collect();
        // a single dip is not enough; two in a row raise; 3.1 and one 3.3 do not clear (3.2
        // needed twice in a row); 3.25 then 3.3 clear; nothing is raised twice meanwhile
        assert_eq!(
            raised,
            [false, false, false, false, true, false, false, false, false, false, false]
        );
        assert!(!b.is_active());
        assert!(!b.update(f64::NAN, 3.0, rule));
    }
}
