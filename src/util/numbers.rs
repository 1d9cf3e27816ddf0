//! `N` numbers written `A,B,...` on a command line (`--dh-error 0.3,0.03`, `--camera-error
//! X,Y,Z,RX,RY,RZ`): parsed whole, each finite, the count exact; the error says what was
//! wanted and what was given.

use std::str::FromStr;

/// Exactly `N` finite numbers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Numbers<const N: usize>(pub [f64; N]);

impl<const N: usize> FromStr for Numbers<N> {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        if parts.len() != N {
            return Err(format!(
                "takes {N} comma-separated numbers, got {} in '{s}'",
                parts.len()
            ));
        }
        let mut v = [0.0; N];
        for (slot, p) in v.iter_mut().zip(&parts) {
            *slot = match p.parse::<f64>() {
                Ok(x) if x.is_finite() => x,
                _ => return Err(format!("'{p}' is not a finite number")),
            };
        }
        Ok(Numbers(v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_count_and_every_number_are_checked() {
        assert_eq!("1, -2.5".parse::<Numbers<2>>(), Ok(Numbers([1.0, -2.5])));
        let e = "1,2,3".parse::<Numbers<2>>().unwrap_err();
        assert!(e.contains("takes 2 comma-separated numbers, got 3"), "{e}");
        let e = "1,inf".parse::<Numbers<2>>().unwrap_err();
        assert!(e.contains("'inf' is not a finite number"), "{e}");
        assert!("".parse::<Numbers<1>>().is_err());
    }
}
