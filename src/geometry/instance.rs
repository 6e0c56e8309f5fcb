//! Instance ids: the one type every per-pixel instance map uses (the renderer's id buffer, the
//! simulator's GT and degraded segmentation maps, masks read from BOP folders, the boundaries
//! O/E of paper §III-B-1 and MoPR's instances), so a rendered map and an observed map compare
//! directly.

/// Index of an instance in a per-pixel instance map.
pub type InstanceId = u32;

/// Id of pixels that belong to no instance (background, tote, floor).
pub const NO_INSTANCE: InstanceId = InstanceId::MAX;
