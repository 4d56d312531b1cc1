use thiserror::Error;

/// Why a kinematic computation has no usable answer.
///
/// `Copy` and allocation-free: these errors can occur inside a control cycle.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum KinematicsError {
    /// The platform position is out of reach of one arm (IGM).
    #[error("point out of reach of arm {arm}")]
    Unreachable {
        /// Arm index, 1-based.
        arm: usize,
    },
    /// The three forearm spheres do not meet: the joint angles cannot be assembled (DGM).
    #[error("joint angles cannot be assembled: the forearm spheres do not intersect")]
    NotAssemblable,
    /// The platform lies in (or next to) the plane of the elbows: `det J_x ≈ 0`,
    /// the two DGM roots merge and the platform is not controllable there.
    #[error("parallel singularity: platform in the plane of the elbows")]
    ParallelSingularity,
    /// A forearm is aligned with its upper arm (`s_iᵀ b_i ≈ 0`): the workspace boundary.
    #[error("serial singularity: arm {arm} at the workspace boundary")]
    BoundarySingularity {
        /// Arm index, 1-based.
        arm: usize,
    },
    /// An input was NaN or infinite.
    #[error("non-finite input")]
    NonFinite,
}
