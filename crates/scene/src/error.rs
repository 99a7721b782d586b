//! The crate's one error type.

use std::path::PathBuf;

/// Everything that can go wrong loading, building or writing a scene.
///
/// Messages are lower-case, name the file (or the scene) and the reason.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SceneError {
    /// The file could not be read (missing, permissions, ...).
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The gltf crate cannot parse a glTF / GLB file or import its buffers or images
    /// (truncated, bad JSON, missing buffer, ...).
    #[error("invalid gltf file {}: {}{source}", path.display(), gltf_context(source))]
    Gltf {
        /// The file.
        path: PathBuf,
        /// The gltf crate's error (boxed: it is large).
        #[source]
        source: Box<gltf::Error>,
    },
    /// A glTF / GLB file parses but its content is unusable (empty, a node cycle, a
    /// primitive without positions, ...).
    #[error("invalid gltf file {}: {reason}", path.display())]
    GltfContent {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A Wavefront OBJ file is malformed.
    #[error("invalid obj file {}: line {line}: {reason}", path.display())]
    Obj {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// The file extension is not one we read.
    #[error("unsupported scene format {} (expected .glb, .gltf or .obj)", path.display())]
    UnsupportedFormat {
        /// The file.
        path: PathBuf,
    },
    /// The file parsed but holds no triangles.
    #[error("scene {} has no triangles", path.display())]
    NoTriangles {
        /// The file.
        path: PathBuf,
    },
    /// The navmesh has no walkable polygon for the configured agent.
    #[error("no walkable floor in {scene}: {reason}")]
    NoWalkableFloor {
        /// The scene (file path or a description such as `procedural house seed 3`).
        scene: String,
        /// Why (e.g. no upward-facing triangle, everything too low for the agent).
        reason: String,
    },
    /// The scene does not fit the navmesh builder's limits.
    #[error("navmesh build failed for {scene}: {reason}")]
    Navmesh {
        /// The scene.
        scene: String,
        /// Which limit.
        reason: String,
    },
    /// A step of the navmesh builder (Recast, polyanya) failed.
    #[error("navmesh build failed for {scene}: {step}: {source}")]
    NavmeshStep {
        /// The scene.
        scene: String,
        /// The step (`heightfield`, `regions`, `detail mesh`, `polyanya`, ...).
        step: &'static str,
        /// The library's error (most of rerecast's error types are not public, hence boxed).
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A configuration value is out of its valid range.
    #[error("invalid config: {0}")]
    InvalidConfig(String),
}

impl SceneError {
    /// Replaces the scene name of a navmesh error (e.g. `mesh` → the file path).
    pub fn with_scene(self, name: &str) -> Self {
        match self {
            SceneError::NoWalkableFloor { reason, .. } => SceneError::NoWalkableFloor {
                scene: name.to_string(),
                reason,
            },
            SceneError::Navmesh { reason, .. } => SceneError::Navmesh {
                scene: name.to_string(),
                reason,
            },
            SceneError::NavmeshStep { step, source, .. } => SceneError::NavmeshStep {
                scene: name.to_string(),
                step,
                source,
            },
            other => other,
        }
    }
}

/// What a gltf error is about, before its own message (the crate's words are terse).
fn gltf_context(e: &gltf::Error) -> &'static str {
    match e {
        gltf::Error::Binary(_) => "bad glb container (truncated or corrupt?): ",
        gltf::Error::Deserialize(_) => "bad json: ",
        _ => "",
    }
}

/// `Result` with this crate's [`SceneError`].
pub type Result<T> = std::result::Result<T, SceneError>;

// the crate's own modules say `Error` (short, and their code unchanged by the rename); the
// public name follows the workspace rule `{Crate}Error`
pub(crate) use self::SceneError as Error;
