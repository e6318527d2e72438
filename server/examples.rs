//! The built-in example plants (the JSON files under `examples/`), compiled into the binary
//! so the studio starts with them preloaded.

use serde::Serialize;

/// One built-in example.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Example {
    /// Identifier (file stem).
    pub id: &'static str,
    /// What it shows.
    pub title: &'static str,
    /// The request JSON (a design request with a `simulation` section).
    pub json: &'static str,
}

/// All built-in examples.
pub const EXAMPLES: &[Example] = &[
    Example {
        id: "matched",
        title: "Case 1: matched uncertainty, Route B output surface",
        json: include_str!("../examples/matched.json"),
    },
    Example {
        id: "mismatched",
        title: "Case 2: mismatched uncertainty, LMI (37) and LK certificates",
        json: include_str!("../examples/mismatched.json"),
    },
    Example {
        id: "tradeoff",
        title: "Trade-off: two free surface parameters, a Pareto set with a real choice",
        json: include_str!("../examples/tradeoff.json"),
    },
    Example {
        id: "route_a_unrealizable",
        title: "Route A spectrum {-2, -3} not realizable from the output",
        json: include_str!("../examples/route_a_unrealizable.json"),
    },
    Example {
        id: "infeasible",
        title: "Infeasible: every output surface leaves an undamped sliding motion",
        json: include_str!("../examples/infeasible.json"),
    },
];

/// Look an example up by id.
pub fn find(id: &str) -> Option<&'static Example> {
    EXAMPLES.iter().find(|e| e.id == id)
}
