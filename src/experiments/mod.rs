//! Measurement harnesses (DESIGN §2 `experiments/`): experiments that run the algorithms on
//! simulated totes and score them with [`crate::eval`]. They sit at the top of the library,
//! beside the CLI, and may use every layer; nothing below imports them.
//!
//! - [`hypotheses`]: how often the GT rotation is among LINE-2D's top-K pose hypotheses
//!   (issue #4; `glint eval-hypotheses`);
//! - [`reason_analysis`]: where each instance is lost in MoPR, and the agreement of the
//!   estimated occlusion latents with the GT (issue #12; `glint analyze-reason`).

pub mod hypotheses;
pub mod reason_analysis;
