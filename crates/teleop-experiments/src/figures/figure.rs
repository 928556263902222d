//! A named SVG figure and where in the report it belongs.

use serde::Serialize;

/// Where in the report a figure belongs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FigureGroup {
    /// The joystick uncertainty maps (paper fig. 1).
    JoystickMap,
    /// Training populations (the D_train panels of figs. 3, 4 and 9).
    TrainingData,
    /// Our simulated users' runs (figs. 3-9).
    OurRuns,
    /// The authors' published runs, replayed.
    AuthorsRuns,
    /// Input schemes: coverage bars and flag timelines (figs. 5 and 11).
    InputSchemes,
    /// Per-trajectory coverage (beyond the paper).
    TrajectoryCoverage,
    /// Coverage against the labels used, per query policy (issue 30).
    FewerLabels,
    /// Each fitted annotator's residuals (issue 31): shown in the report's
    /// fitted-people section beside its tables, not among the figures.
    FittedPeople,
    /// The controller learning its user over a session (issue 32): shown in
    /// the report's section of that name, not among the figures.
    Adaptation,
    /// Alice against Bob, U_t against beta and the flagged path: the one
    /// figure of the report's first screen ("At a glance", issue 33).
    Glance,
}

impl FigureGroup {
    /// Every group of the report's Figures section, in report order
    /// ([`FigureGroup::FittedPeople`] sits with the fitted people's tables,
    /// [`FigureGroup::Glance`] on the first screen).
    pub const ALL: [FigureGroup; 7] = [
        FigureGroup::JoystickMap,
        FigureGroup::TrainingData,
        FigureGroup::OurRuns,
        FigureGroup::AuthorsRuns,
        FigureGroup::InputSchemes,
        FigureGroup::TrajectoryCoverage,
        FigureGroup::FewerLabels,
    ];

    /// The report's heading for the group.
    pub fn heading(self) -> &'static str {
        match self {
            FigureGroup::JoystickMap => {
                "Figure 1: where in the joystick's input space the robot is unsure"
            }
            FigureGroup::TrainingData => {
                "D_train: the training populations (figs. 3, 4 and 9, left)"
            }
            FigureGroup::OurRuns => {
                "Our simulated users: calibration over time, intervals, flagged paths, rolling coverage (figs. 3-9)"
            }
            FigureGroup::AuthorsRuns => {
                "The authors' published runs, replayed (figs. 3-9 from their data)"
            }
            FigureGroup::InputSchemes => {
                "Input schemes: coverage and flag timelines (figs. 5 and 11)"
            }
            FigureGroup::TrajectoryCoverage => "Per-trajectory coverage (beyond the paper)",
            FigureGroup::FewerLabels => {
                "Calibrating on a fraction of the labels (beyond the paper)"
            }
            FigureGroup::FittedPeople => {
                "Fitted people: each annotator's residuals under its own fit"
            }
            FigureGroup::Adaptation => "The controller learns its user",
            FigureGroup::Glance => "Alice against Bob: U_t against beta and the flagged path",
        }
    }
}

/// A named SVG figure.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// File stem under `figures/`.
    pub name: String,
    /// Caption.
    pub caption: String,
    /// Where in the report it belongs.
    pub group: FigureGroup,
    /// SVG text (not serialised into results.json).
    #[serde(skip)]
    pub svg: String,
}
