//! # ptrank-experiments
//!
//! The paper's studies as library calls, each writing results (CSV, Markdown, PNG): the
//! grid world ([`gridworld`]: Tables 1–2 and the sweeps of Figs. 7–8), the control tasks
//! ([`control`]: Table 3) and the ultrasound study
//! on the simulated phantom ([`ultrasound`]: Figs. 10–13). Figures are drawn by
//! [`plot`] with an embedded font, so no system fonts are needed.

pub mod control;
pub mod gridworld;
pub mod plot;
pub mod ultrasound;
