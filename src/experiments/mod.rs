//! Measurement harnesses (DESIGN §2 `experiments/`): experiments that run the algorithms on
//! simulated totes and score them with [`crate::eval`]. They sit at the top of the library,
//! beside the CLI, and may use every layer; nothing below imports them.
//!
//! - [`hypotheses`]: how often the GT rotation is among LINE-2D's top-K pose hypotheses
//!   (issue #4; `glint eval-hypotheses`).

pub mod hypotheses;
