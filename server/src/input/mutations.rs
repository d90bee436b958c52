//! Generated scenario documents for property tests: a valid document (a preset, or a
//! small partial one) with a few mutations: fields removed, values of the wrong type,
//! extreme numbers (1e308, -0.0, subnormals, integers past 2^53), unknown fields, long
//! arrays, nested nonsense.
//!
//! One generator, two users: the property test of the parse + validation path
//! (`input::proptests`) and the end-to-end suite (`tests/e2e/reliability.rs`, which
//! includes this file by `#[path]`), so that it needs only proptest, serde_json and
//! sim-core.

use proptest::prelude::*;
use proptest::sample::Index;
use serde_json::{Map, Value, json};

/// The valid documents mutations start from: every preset, resolved, and a few partial
/// documents that defaults complete.
pub fn seeds() -> Vec<Value> {
    let mut documents: Vec<Value> = sim_core::presets()
        .into_iter()
        .map(|p| serde_json::to_value(&p.scenario).expect("a preset serialises"))
        .collect();
    documents.push(json!({}));
    documents.push(json!({ "duration_s": 2 }));
    documents.push(json!({ "duration_s": 1, "solver": { "output_interval_s": 0.01 } }));
    documents
}

/// One change to a document, at the node `Index` picks among all its nodes.
#[derive(Debug, Clone)]
pub enum Mutation {
    /// Removes the node from its object or array.
    Remove(Index),
    /// Puts `Value` in the node's place (the root included).
    Replace(Index, Value),
    /// Adds the field `String` to the node, if it is an object (an unknown field, mostly).
    Insert(Index, String, Value),
    /// Puts an array of `usize` copies of `Value` in the node's place.
    Grow(Index, usize, Value),
}

/// A number a validator must survive.
fn odd_number() -> impl Strategy<Value = Value> {
    prop_oneof![
        prop::sample::select(vec![
            json!(1e308),
            json!(-1e308),
            json!(f64::MAX),
            json!(f64::MIN),
            json!(f64::MIN_POSITIVE),
            json!(5e-324),
            json!(-5e-324),
            json!(1e-300),
            json!(-0.0),
            json!(0),
            json!(-1),
            json!(1),
            json!(i64::MAX),
            json!(i64::MIN),
            json!(u64::MAX),
            json!(9_007_199_254_740_993_u64),
            json!(0.5),
            json!(1e-7),
            json!(3600),
            json!(1e6),
        ]),
        any::<f64>()
            .prop_filter("JSON numbers are finite", |x| x.is_finite())
            .prop_map(|x| json!(x)),
        any::<i64>().prop_map(|x| json!(x)),
        (-1e4..1e4f64).prop_map(|x| json!(x)),
    ]
}

/// A scalar of any JSON type.
fn odd_scalar() -> impl Strategy<Value = Value> {
    prop_oneof![
        4 => odd_number(),
        1 => Just(Value::Null),
        1 => any::<bool>().prop_map(Value::Bool),
        2 => prop::sample::select(vec![
            "", "x", "NaN", "inf", "-Infinity", "1e308", "transient", "characteristic",
            "\u{202e}evil", "\u{0}", "é",
        ])
        .prop_map(|s| json!(s)),
        1 => "[a-z_]{0,12}".prop_map(Value::String),
    ]
}

/// Any JSON value, nested a few levels.
pub fn odd_value() -> impl Strategy<Value = Value> {
    odd_scalar().prop_recursive(4, 32, 6, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..6).prop_map(Value::Array),
            prop::collection::vec(("[a-z_]{1,12}", inner), 0..6)
                .prop_map(|fields| Value::Object(fields.into_iter().collect::<Map<_, _>>())),
        ]
    })
}

/// A field name: one the scenario has somewhere, or an unknown one.
fn field_name() -> impl Strategy<Value = String> {
    prop_oneof![
        prop::sample::select(vec![
            "duration_s",
            "solver",
            "step_s",
            "output_interval_s",
            "engine",
            "n2_rpm",
            "hydraulics",
            "leakage_coefficient",
            "gcu",
            "kp",
            "characteristic",
            "run_s",
            "disturbances",
            "analysis",
        ])
        .prop_map(str::to_string),
        "[a-zA-Z_]{1,16}",
    ]
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        3 => any::<Index>().prop_map(Mutation::Remove),
        6 => (any::<Index>(), odd_value()).prop_map(|(at, v)| Mutation::Replace(at, v)),
        4 => (any::<Index>(), odd_number()).prop_map(|(at, v)| Mutation::Replace(at, v)),
        2 => (any::<Index>(), field_name(), odd_value())
            .prop_map(|(at, name, v)| Mutation::Insert(at, name, v)),
        1 => (
            any::<Index>(),
            0..3000usize,
            prop_oneof![odd_number(), (odd_number(), odd_number()).prop_map(|(a, b)| json!([a, b]))],
        )
            .prop_map(|(at, n, v)| Mutation::Grow(at, n, v)),
    ]
}

/// A generated document: a seed and one to four mutations of it.
pub fn document() -> impl Strategy<Value = Value> {
    let seeds = seeds();
    (
        prop::sample::select(seeds),
        prop::collection::vec(mutation(), 1..=4),
    )
        .prop_map(|(mut document, mutations)| {
            for m in &mutations {
                apply(&mut document, m);
            }
            document
        })
}

/// One step of a path to a node.
#[derive(Debug, Clone)]
enum Step {
    Key(String),
    At(usize),
}

/// The paths of every node of `value`, the root (an empty path) first.
fn paths(value: &Value) -> Vec<Vec<Step>> {
    let mut all = Vec::new();
    let mut stack = vec![(Vec::new(), value)];
    while let Some((path, node)) = stack.pop() {
        match node {
            Value::Object(fields) => {
                for (key, child) in fields {
                    let mut p = path.clone();
                    p.push(Step::Key(key.clone()));
                    stack.push((p, child));
                }
            }
            Value::Array(items) => {
                for (i, child) in items.iter().enumerate() {
                    let mut p = path.clone();
                    p.push(Step::At(i));
                    stack.push((p, child));
                }
            }
            _ => {}
        }
        all.push(path);
    }
    all
}

fn node_mut<'a>(value: &'a mut Value, path: &[Step]) -> Option<&'a mut Value> {
    path.iter().try_fold(value, |node, step| match step {
        Step::Key(key) => node.get_mut(key.as_str()),
        Step::At(i) => node.get_mut(*i),
    })
}

/// Applies `mutation` to `document`.
pub fn apply(document: &mut Value, mutation: &Mutation) {
    let all = paths(document);
    let pick = |at: &Index| all[at.index(all.len())].clone();
    match mutation {
        Mutation::Remove(at) => {
            let path = pick(at);
            if let Some((last, parent)) = path.split_last()
                && let Some(parent) = node_mut(document, parent)
            {
                match (parent, last) {
                    (Value::Object(fields), Step::Key(key)) => {
                        fields.remove(key);
                    }
                    (Value::Array(items), Step::At(i)) if *i < items.len() => {
                        items.remove(*i);
                    }
                    _ => {}
                }
            }
        }
        Mutation::Replace(at, value) => {
            if let Some(node) = node_mut(document, &pick(at)) {
                *node = value.clone();
            }
        }
        Mutation::Insert(at, name, value) => {
            if let Some(Value::Object(fields)) = node_mut(document, &pick(at)) {
                fields.insert(name.clone(), value.clone());
            }
        }
        Mutation::Grow(at, n, value) => {
            if let Some(node) = node_mut(document, &pick(at)) {
                *node = Value::Array(vec![value.clone(); *n]);
            }
        }
    }
}
