//! Argument parsers shared by several commands: the control tasks come from
//! [`ControlTask::ALL`], so the task list and its names exist once, in the library.

use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use ptrank_experiments::control::ControlTask;

/// A task as a possible value of `--env`, with its one-line description.
pub fn task_value(t: ControlTask) -> PossibleValue {
    PossibleValue::new(t.name()).help(t.about())
}

/// `--env` of the control commands: one of [`ControlTask::ALL`] by [`ControlTask::name`].
pub fn task_parser() -> impl TypedValueParser<Value = ControlTask> {
    PossibleValuesParser::new(ControlTask::ALL.map(task_value))
        .map(|s| ControlTask::from_name(&s).expect("clap admits only the tasks' names"))
}
