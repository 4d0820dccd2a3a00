//! WGSL declarations generated from their Rust definitions, so that host and shaders
//! cannot disagree on a layout, a slot or a binding: `gpu_struct!` declares a
//! `#[repr(C)]` struct together with its WGSL `struct`, `u32_consts!` a set of constants
//! together with their WGSL `const`s, and [`Binding`] a table entry of group 0 with its
//! `var` declaration. `layout::prelude` joins them ahead of `common.wgsl`.

/// A host type with a WGSL spelling of the same size and alignment in a buffer (a vec3
/// is 16-aligned in WGSL only: the layout test in `layout.rs` catches a misplaced one).
pub trait WgslType {
    /// The WGSL type.
    const WGSL: &'static str;
}

macro_rules! wgsl_type {
    ($($rust:ty => $wgsl:literal),* $(,)?) => {
        $(impl WgslType for $rust {
            const WGSL: &'static str = $wgsl;
        })*
    };
}

wgsl_type! {
    f32 => "f32",
    u32 => "u32",
    i32 => "i32",
    [f32; 3] => "vec3<f32>",
    [u32; 3] => "vec3<u32>",
    [i32; 3] => "vec3<i32>",
}

/// One member of a GPU-visible struct as the host lays it out.
#[derive(Debug, Clone, Copy)]
pub struct Member {
    /// Field name, the same in Rust and WGSL.
    pub name: &'static str,
    /// WGSL type.
    pub wgsl_type: &'static str,
    /// Byte offset in the `#[repr(C)]` struct.
    pub offset: usize,
    /// Bytes of the field.
    pub size: usize,
}

/// A `#[repr(C)]` struct that the shaders read, declared by `gpu_struct!`.
pub trait GpuStruct: bytemuck::Pod {
    /// Name of the WGSL struct.
    const WGSL_NAME: &'static str;
    /// The fields in declaration order.
    const MEMBERS: &'static [Member];

    /// The WGSL declaration of the struct.
    fn wgsl() -> String {
        let members: String = Self::MEMBERS
            .iter()
            .map(|m| format!("    {}: {},\n", m.name, m.wgsl_type))
            .collect();
        format!("struct {} {{\n{members}}};\n", Self::WGSL_NAME)
    }
}

/// Declares a `#[repr(C)]` `Pod` struct of [`WgslType`] fields and implements
/// [`GpuStruct`] for it: `pub struct Host as Wgsl { /// doc \n pub field: Type, … }`.
macro_rules! gpu_struct {
    (
        $(#[$meta:meta])*
        pub struct $name:ident as $wgsl:ident {
            $($(#[$field_meta:meta])* pub $field:ident: $ty:ty,)*
        }
    ) => {
        $(#[$meta])*
        #[repr(C)]
        #[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
        pub struct $name {
            $($(#[$field_meta])* pub $field: $ty,)*
        }

        impl $crate::wgsl::GpuStruct for $name {
            const WGSL_NAME: &'static str = stringify!($wgsl);
            const MEMBERS: &'static [$crate::wgsl::Member] = &[$($crate::wgsl::Member {
                name: stringify!($field),
                wgsl_type: <$ty as $crate::wgsl::WgslType>::WGSL,
                offset: std::mem::offset_of!($name, $field),
                size: std::mem::size_of::<$ty>(),
            }),*];
        }
    };
}

/// Declares `pub const NAME: Type = value;` for each entry and `pub const WGSL`, the same
/// constants as WGSL `const PREFIX_NAME: u32 = valueu;` lines.
macro_rules! u32_consts {
    (
        $ty:ty, prefix $prefix:literal;
        $($(#[$meta:meta])* $name:ident = $value:literal,)*
    ) => {
        $($(#[$meta])* pub const $name: $ty = $value;)*

        /// These constants as WGSL declarations.
        pub const WGSL: &str = concat!($(
            "const ", $prefix, stringify!($name), ": u32 = ", $value, "u;\n",
        )*);
    };
}

pub(crate) use {gpu_struct, u32_consts};

/// How the shaders access a binding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// A uniform buffer.
    Uniform,
    /// A read-only storage buffer.
    Read,
    /// A read-write storage buffer.
    ReadWrite,
}

/// One binding of group 0.
#[derive(Debug, Clone, Copy)]
pub struct Binding {
    /// Binding index.
    pub index: u32,
    /// Access from the shaders.
    pub access: Access,
    /// Name of the WGSL variable.
    pub var: &'static str,
    /// WGSL type of the variable.
    pub wgsl_type: &'static str,
    /// Name of the buffer in the plan.
    pub plan_name: &'static str,
}

impl Binding {
    /// The WGSL declaration of the binding.
    pub fn wgsl(&self) -> String {
        let space = match self.access {
            Access::Uniform => "uniform",
            Access::Read => "storage, read",
            Access::ReadWrite => "storage, read_write",
        };
        format!(
            "@group(0) @binding({}) var<{space}> {}: {};\n",
            self.index, self.var, self.wgsl_type
        )
    }
}

/// Declares `pub const NAME: u32 = index;` for each binding, `COUNT` and `ALL`, the table
/// of [`Binding`]s by index (checked at compile time to be numbered 0, 1, …):
/// `/// doc \n NAME = index: Access var: "wgsl type", "plan name";`.
macro_rules! bindings {
    ($(
        $(#[$meta:meta])*
        $name:ident = $index:literal: $access:ident $var:ident: $ty:literal, $plan:literal;
    )*) => {
        $($(#[$meta])* pub const $name: u32 = $index;)*

        /// Number of bindings.
        pub const COUNT: u32 = [$($index),*].len() as u32;

        /// Every binding, by index.
        pub const ALL: [$crate::wgsl::Binding; COUNT as usize] = [$($crate::wgsl::Binding {
            index: $index,
            access: $crate::wgsl::Access::$access,
            var: stringify!($var),
            wgsl_type: $ty,
            plan_name: $plan,
        }),*];

        const _: () = {
            let mut k = 0;
            while k < ALL.len() {
                assert!(ALL[k].index == k as u32, "bindings must be numbered 0, 1, …");
                k += 1;
            }
        };
    };
}

pub(crate) use bindings;
