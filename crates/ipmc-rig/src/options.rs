//! The one options style of `docs/ARCHITECTURE.md`, written once: a settings struct with
//! private fields, its builder holding one, a chainable setter and a getter per setting.

/// Declares `$options` (private fields) and `$builder` (a `$options` being set up), with a
/// setter on the builder and a getter on the options for each field, both documented by the
/// field's doc. `copy` fields are read back by value, `ref` fields by reference. The builder's
/// `build()` and the options' `builder(..)` or `Default` are written beside each use.
macro_rules! options {
    (
        $(#[$attr:meta])*
        pub struct $options:ident;
        $(#[$battr:meta])*
        pub struct $builder:ident;
        {
            $( $(#[$doc:meta])* $kind:ident $name:ident: $ty:ty, )*
        }
    ) => {
        $(#[$attr])*
        pub struct $options {
            $( $name: $ty, )*
        }

        $(#[$battr])*
        #[derive(Debug, Clone)]
        #[must_use = "a builder does nothing until build() is called"]
        pub struct $builder($options);

        impl $builder {
            $(
                $(#[$doc])*
                pub fn $name(mut self, $name: $ty) -> Self {
                    self.0.$name = $name;
                    self
                }
            )*
        }

        impl $options {
            $( $crate::options::options!(@get $kind $(#[$doc])* $name: $ty); )*
        }
    };
    (@get copy $(#[$doc:meta])* $name:ident: $ty:ty) => {
        $(#[$doc])*
        pub fn $name(&self) -> $ty {
            self.$name
        }
    };
    (@get ref $(#[$doc:meta])* $name:ident: $ty:ty) => {
        $(#[$doc])*
        pub fn $name(&self) -> &$ty {
            &self.$name
        }
    };
}

pub(crate) use options;
