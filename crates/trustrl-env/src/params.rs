//! Named physical parameters.
//!
//! Every environment keeps its physics constants (pole length, gravity, maximum torque, …) in a typed
//! struct, e.g. [`crate::classic::CartPoleParams`], with public `f64` fields for typed access. The same
//! struct implements [`PhysicalParams`], so wrappers that randomize, drift or attack dynamics can read
//! and change any environment's parameters by name, with range checks, without knowing its type.

use crate::{EnvError, Result};

/// Description of one parameter: its name, default and valid closed range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamSpec {
    pub name: &'static str,
    pub default: f64,
    pub min: f64,
    pub max: f64,
    /// Unit and meaning, one line.
    pub doc: &'static str,
}

/// By-name access to an environment's physical parameters.
pub trait PhysicalParams: std::fmt::Debug + Send + Sync {
    /// All parameters, in a fixed order.
    fn specs(&self) -> &'static [ParamSpec];
    /// Current value of `name`, or `None` if there is no such parameter.
    fn get(&self, name: &str) -> Option<f64>;
    /// Writes a value without range checks; use [`PhysicalParams::set`].
    #[doc(hidden)]
    fn set_unchecked(&mut self, name: &str, value: f64) -> bool;

    /// Sets `name` to `value` after checking that it is finite and within its range.
    fn set(&mut self, name: &str, value: f64) -> Result<()> {
        let spec = self.specs().iter().find(|s| s.name == name).ok_or_else(|| self.unknown(name))?;
        if !value.is_finite() || value < spec.min || value > spec.max {
            return Err(EnvError::InvalidParam {
                name: name.to_string(),
                value,
                reason: format!("must be finite and within [{}, {}]", spec.min, spec.max),
            });
        }
        self.set_unchecked(name, value);
        Ok(())
    }
    /// `(name, value)` for every parameter.
    fn values(&self) -> Vec<(&'static str, f64)> {
        self.specs().iter().map(|s| (s.name, self.get(s.name).unwrap_or(f64::NAN))).collect()
    }
    #[doc(hidden)]
    fn unknown(&self, name: &str) -> EnvError {
        let known: Vec<_> = self.specs().iter().map(|s| s.name).collect();
        let known = if known.is_empty() { "(none)".to_string() } else { known.join(", ") };
        EnvError::UnknownParam { name: name.to_string(), known }
    }
}

/// An environment without physical parameters.
impl PhysicalParams for () {
    fn specs(&self) -> &'static [ParamSpec] {
        &[]
    }
    fn get(&self, _: &str) -> Option<f64> {
        None
    }
    fn set_unchecked(&mut self, _: &str, _: f64) -> bool {
        false
    }
}

/// Declares a parameter struct with documented `f64` fields, defaults and valid ranges, and implements
/// [`PhysicalParams`] and `Default` for it.
///
/// ```
/// trustrl_env::physical_params! {
///     /// Parameters of my robot.
///     pub struct RobotParams {
///         /// Link mass [kg].
///         mass: 1.0, [0.01, 100.0], "link mass [kg]";
///     }
/// }
/// let p = RobotParams::default();
/// assert_eq!(p.mass, 1.0);
/// ```
#[macro_export]
macro_rules! physical_params {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $( $(#[$fmeta:meta])* $field:ident : $default:expr, [$min:expr, $max:expr], $doc:literal; )*
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub struct $name {
            $( $(#[$fmeta])* pub $field: f64, )*
        }
        impl Default for $name {
            fn default() -> Self {
                Self { $( $field: $default, )* }
            }
        }
        impl $crate::PhysicalParams for $name {
            fn specs(&self) -> &'static [$crate::ParamSpec] {
                const SPECS: &[$crate::ParamSpec] = &[
                    $( $crate::ParamSpec { name: stringify!($field), default: $default, min: $min, max: $max, doc: $doc }, )*
                ];
                SPECS
            }
            fn get(&self, name: &str) -> Option<f64> {
                match name {
                    $( stringify!($field) => Some(self.$field), )*
                    _ => None,
                }
            }
            fn set_unchecked(&mut self, name: &str, value: f64) -> bool {
                match name {
                    $( stringify!($field) => { self.$field = value; true } )*
                    _ => false,
                }
            }
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    physical_params! {
        /// Test parameters.
        pub struct P {
            /// a length
            length: 0.5, [0.01, 10.0], "length [m]";
            gravity: 9.8, [0.0, 100.0], "gravity [m/s^2]";
        }
    }

    #[test]
    fn get_set_by_name_with_range_checks() {
        let mut p = P::default();
        assert_eq!(p.get("length"), Some(0.5));
        p.set("length", 1.5).unwrap();
        assert_eq!(p.length, 1.5);
        assert!(matches!(p.set("length", 11.0), Err(EnvError::InvalidParam { .. })));
        assert!(matches!(p.set("length", f64::NAN), Err(EnvError::InvalidParam { .. })));
        let e = p.set("lenght", 1.0).unwrap_err();
        assert!(e.to_string().contains("lenght") && e.to_string().contains("length, gravity"), "{e}");
        assert_eq!(p.values(), vec![("length", 1.5), ("gravity", 9.8)]);
        assert_eq!(p.length, 1.5, "failed sets leave the value alone");
    }
}
