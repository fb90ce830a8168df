//! The project's own NAO models (`nao-model/` in the repository), embedded at build time.

/// NAO H25 V5 model (`nao-model/nao-v5.urdf`), total mass 5.30535 kg.
pub const NAO_V5_URDF: &str = include_str!("../../../nao-model/nao-v5.urdf");

/// NAO H25 V6 model (`nao-model/nao-v6.urdf`): the V5 model with the V6 head
/// (0.65937 kg), total mass 5.35939 kg.
pub const NAO_V6_URDF: &str = include_str!("../../../nao-model/nao-v6.urdf");

/// A bundled model by name: `"nao-v5"` / `"nao-v6"` (also accepted with a `.urdf`
/// suffix). Returns `None` for any other name.
pub fn by_name(name: &str) -> Option<&'static str> {
    match name.strip_suffix(".urdf").unwrap_or(name) {
        "nao-v5" => Some(NAO_V5_URDF),
        "nao-v6" => Some(NAO_V6_URDF),
        _ => None,
    }
}
