//! JSON integers as JSON Schema counts them: `285` and `285.0` are the same integer (JSON
//! Schema 2020-12 §6.1.1: an integer is a number with a zero fractional part). serde reads
//! `285.0` into a `u32` as an error; every integer member of a request reads through here
//! instead, so what the OpenAPI document calls an integer is what the studio accepts.
//!
//! ```
//! #[derive(serde::Deserialize)]
//! struct Settings {
//!     #[serde(deserialize_with = "ftsmc_studio::json_int::integer")]
//!     max_iter: u32,
//! }
//! let a: Settings = serde_json::from_str(r#"{"max_iter": 200}"#).unwrap();
//! let b: Settings = serde_json::from_str(r#"{"max_iter": 200.0}"#).unwrap();
//! assert_eq!((a.max_iter, b.max_iter), (200, 200));
//! assert!(serde_json::from_str::<Settings>(r#"{"max_iter": 200.5}"#).is_err());
//! assert!(serde_json::from_str::<Settings>(r#"{"max_iter": -1}"#).is_err());
//! ```

use std::fmt;
use std::marker::PhantomData;

use serde::de::{self, Deserialize, Deserializer, Visitor};

/// The largest integer every f64 up to it represents exactly (2⁵³).
const EXACT_F64: f64 = 9_007_199_254_740_992.0;

/// A non-negative integer read from a JSON integer or an integral JSON number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Integer<T>(pub T);

struct IntegerVisitor<T>(PhantomData<T>);

impl<T: TryFrom<u64>> IntegerVisitor<T> {
    fn fit<E: de::Error>(v: u64) -> Result<Integer<T>, E> {
        T::try_from(v).map(Integer).map_err(|_| E::invalid_value(de::Unexpected::Unsigned(v), &"a smaller integer"))
    }
}

impl<'de, T: TryFrom<u64>> Visitor<'de> for IntegerVisitor<T> {
    type Value = Integer<T>;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a non-negative integer")
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Self::Value, E> {
        Self::fit(v)
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<Self::Value, E> {
        match u64::try_from(v) {
            Ok(u) => Self::fit(u),
            Err(_) => Err(E::invalid_value(de::Unexpected::Signed(v), &self)),
        }
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Self::Value, E> {
        if v.is_finite() && v.fract() == 0.0 && (0.0..=EXACT_F64).contains(&v) {
            Self::fit(v as u64)
        } else {
            Err(E::invalid_value(de::Unexpected::Float(v), &self))
        }
    }
}

impl<'de, T: TryFrom<u64>> Deserialize<'de> for Integer<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(IntegerVisitor(PhantomData))
    }
}

/// `deserialize_with` for an integer member.
pub fn integer<'de, D: Deserializer<'de>, T: TryFrom<u64>>(d: D) -> Result<T, D::Error> {
    Integer::<T>::deserialize(d).map(|i| i.0)
}

/// `deserialize_with` for an optional integer member (`null` or absent is `None`; absent
/// needs `#[serde(default)]` beside it).
pub fn optional<'de, D: Deserializer<'de>, T: TryFrom<u64>>(d: D) -> Result<Option<T>, D::Error> {
    Option::<Integer<T>>::deserialize(d).map(|o| o.map(|i| i.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    struct Probe {
        #[serde(deserialize_with = "integer")]
        a: u8,
        #[serde(default, deserialize_with = "optional")]
        b: Option<usize>,
    }

    #[test]
    fn integral_numbers_are_integers_and_nothing_else_is() {
        let p: Probe = serde_json::from_str(r#"{"a": 7.0, "b": 3}"#).unwrap();
        assert_eq!((p.a, p.b), (7, Some(3)));
        let p: Probe = serde_json::from_str(r#"{"a": 255, "b": null}"#).unwrap();
        assert_eq!((p.a, p.b), (255, None));
        let p: Probe = serde_json::from_str(r#"{"a": 0}"#).unwrap();
        assert_eq!(p.b, None);
        for bad in
            [r#"{"a": 256}"#, r#"{"a": 1.5}"#, r#"{"a": -1}"#, r#"{"a": -0.5}"#, r#"{"a": "3"}"#, r#"{"a": 1e300}"#]
        {
            assert!(serde_json::from_str::<Probe>(bad).is_err(), "{bad}");
        }
    }
}
