//! The enumerations carried inside messages, as `u32` wire codes.
//!
//! A Rust `enum` field in shared memory would be undefined behaviour the moment another
//! process wrote an unknown discriminant, so messages store the raw `u32` and expose typed
//! accessors; `validate()` rejects unknown codes. Code 0 is never a valid state — a zeroed
//! field cannot be mistaken for a real one.

/// Declares a `#[repr(u32)]` enum with `code()`, `from_code()` and `ALL`.
macro_rules! wire_enum {
    (
        $(#[$meta:meta])*
        $name:ident { $( $(#[$vmeta:meta])* $variant:ident = $code:literal ),+ $(,)? }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u32)]
        pub enum $name {
            $( $(#[$vmeta])* $variant = $code ),+
        }

        impl $name {
            /// Every variant, in code order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The wire code.
            pub const fn code(self) -> u32 {
                self as u32
            }

            /// The variant with this wire code, if any.
            pub const fn from_code(code: u32) -> Option<Self> {
                match code {
                    $( $code => Some($name::$variant), )+
                    _ => None,
                }
            }
        }
    };
}
pub(crate) use wire_enum;

wire_enum! {
    /// Quality of a [`TrocarEstimate`](super::TrocarEstimate).
    EstimateStatus {
        /// Measured from markers in this frame.
        Tracking = 1,
        /// No markers this frame; position predicted from the filter.
        Predicted = 2,
        /// Track lost; the position is the last good one and must not be followed.
        Lost = 3,
    }
}

wire_enum! {
    /// On which clock a [`TrocarEstimate`](super::TrocarEstimate)'s `capture_ns` can be read by
    /// its receiver (the Breathing issue, "one clock across PCs").
    CaptureClock {
        /// Sender and receiver share one host's `CLOCK_MONOTONIC` (iceoryx2): offset 0.
        SameHost = 1,
        /// Another host whose offset is known: `capture_ns + clock_offset_ns` is the capture on
        /// the receiver's clock, within `clock_bound_ns`.
        Synchronised = 2,
        /// Another host with no usable offset (not yet, or lost): the receiver must not compare
        /// `capture_ns` with its own clock, so it predicts nothing.
        Unsynchronised = 3,
    }
}

wire_enum! {
    /// Shape of a [`TaskPath`](super::TaskPath) (the papers' teleop and tracking tasks).
    PathKind {
        /// Straight line (000, Table I).
        Line = 1,
        /// Sine (000 Table I; 002 teleop task).
        Sine = 2,
        /// Helix (000, Table I).
        Helix = 3,
        /// Half ellipse (002 teleop task).
        HalfEllipse = 4,
        /// Triangle (002 teleop task).
        Triangle = 5,
        /// Any other polyline.
        Custom = 6,
    }
}

wire_enum! {
    /// The controller the daemon runs (see DESIGN.md, control crate).
    ControllerKind {
        /// No controller active (monitor or gravity hold).
        None = 1,
        /// Cartesian compliance control, baseline of 002.
        Ccc = 2,
        /// Safety-enhanced compliance with RCM orientation planning (002).
        Secs = 3,
        /// Decoupled Cartesian admittance control, baseline of 001.
        Dcac = 4,
        /// Hierarchical RCM-constrained control (001).
        Ihrcc = 5,
        /// Decoupled null-space baseline (000).
        DecoupledNullspace = 6,
        /// Neural-learning-enhanced admittance control (000).
        NeuralAdmittance = 7,
    }
}

wire_enum! {
    /// The safety supervisor's state and its defined reaction.
    SafetyState {
        /// All limits respected.
        Ok = 1,
        /// Holding position.
        Hold = 2,
        /// Trocar frozen at its last good estimate (stale or lost vision).
        FreezeTrocar = 3,
        /// Gravity-compensation hold.
        GravityHold = 4,
        /// Stopped; needs an operator command to leave.
        Stopped = 5,
        /// The daemon is stopping (end of its run, SIGINT/SIGTERM): the torque ramps to zero.
        /// Cycles in this state are not teleoperation, whatever the mode.
        ShuttingDown = 6,
    }
}

wire_enum! {
    /// The daemon's operating mode (DESIGN.md state machine).
    Mode {
        /// Reading state, commanding nothing.
        Monitor = 1,
        /// Hand-guiding the arm.
        HandsOn = 2,
        /// Registering the trocar position.
        RegisterTrocar = 3,
        /// Teleoperation from the master.
        Teleop = 4,
        /// Safe stop.
        SafeStop = 5,
    }
}

wire_enum! {
    /// Mode changes an operator can request with a [`Command`](super::Command).
    CommandKind {
        /// Enter hands-on (hand guiding).
        HandsOn = 1,
        /// Register the trocar at the current tool position.
        RegisterTrocar = 2,
        /// Enter teleoperation.
        Teleop = 3,
        /// Stop.
        Stop = 4,
    }
}

wire_enum! {
    /// Outcome of a [`Command`](super::Command), in its [`Reply`](super::Reply).
    ReplyResult {
        /// Accepted; the mode change is under way.
        Accepted = 1,
        /// Rejected in the current mode or safety state.
        Rejected = 2,
        /// The requested change finished.
        Completed = 3,
    }
}
