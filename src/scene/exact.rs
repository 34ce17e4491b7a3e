//! Fixed-length arrays in scene files, read at exactly their length.
//!
//! serde's `[T; N]` takes the first N elements of a longer TOML array and
//! drops the rest, so `size = [24, 24, 16, 1e300]` would pass as a lattice
//! of 24×24×16. A fourth element is a mistake to report, with the expected
//! length: these read the whole array and refuse any other length.

use serde::de::{Deserialize, Deserializer, Error, Expected};
use std::fmt;

struct Elements(usize);

impl Expected for Elements {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(f, "exactly {} elements", self.0)
    }
}

fn into_array<E: Error, T, const N: usize>(v: Vec<T>) -> Result<[T; N], E> {
    let len = v.len();
    v.try_into().map_err(|_| E::invalid_length(len, &Elements(N)))
}

/// `#[serde(deserialize_with = "exact::array")]` on a `[T; N]` field.
pub fn array<'de, D, T, const N: usize>(d: D) -> Result<[T; N], D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    into_array(Vec::<T>::deserialize(d)?)
}

/// The same for an `Option<[T; N]>` field (which then needs `#[serde(default)]`).
pub fn option<'de, D, T, const N: usize>(d: D) -> Result<Option<[T; N]>, D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    Option::<Vec<T>>::deserialize(d)?.map(into_array).transpose()
}

/// The same for a `Vec<[T; N]>` field: a list of rows of N.
pub fn rows<'de, D, T, const N: usize>(d: D) -> Result<Vec<[T; N]>, D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    Vec::<Vec<T>>::deserialize(d)?.into_iter().map(into_array).collect()
}
