//! The fields two resolved scenario documents differ in, by dotted path, in document
//! order. serde_json's `Value` sorts object keys, so the stored text (written in the
//! struct's field order) is read into an order-keeping tree here instead.

use std::fmt;

use serde::de::{self, Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};
use serde_json::Value;

use super::model::Change;

/// Objects compared whole: the feedforward choice is one value (`"auto"`, `"none"` or a
/// table), not a structure to walk into.
const WHOLE_VALUES: [&str; 1] = ["controller.feedforward"];

/// A JSON document whose objects keep their key order; anything that is not an object
/// (arrays included: they are compared whole) is a leaf.
enum Node {
    Object(Vec<(String, Node)>),
    Leaf(Value),
}

impl Node {
    fn into_value(self) -> Value {
        match self {
            Node::Leaf(value) => value,
            Node::Object(fields) => Value::Object(
                fields
                    .into_iter()
                    .map(|(key, node)| (key, node.into_value()))
                    .collect(),
            ),
        }
    }

    fn to_value(&self) -> Value {
        match self {
            Node::Leaf(value) => value.clone(),
            Node::Object(fields) => Value::Object(
                fields
                    .iter()
                    .map(|(key, node)| (key.clone(), node.to_value()))
                    .collect(),
            ),
        }
    }

    fn field(&self, key: &str) -> Option<&Node> {
        match self {
            Node::Object(fields) => fields.iter().find(|(k, _)| k == key).map(|(_, n)| n),
            Node::Leaf(_) => None,
        }
    }
}

impl<'de> Deserialize<'de> for Node {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Node, D::Error> {
        deserializer.deserialize_any(NodeVisitor)
    }
}

struct NodeVisitor;

impl<'de> Visitor<'de> for NodeVisitor {
    type Value = Node;

    fn expecting(&self, formatter: &mut fmt::Formatter) -> fmt::Result {
        formatter.write_str("a JSON value")
    }

    fn visit_bool<E: de::Error>(self, v: bool) -> Result<Node, E> {
        Ok(Node::Leaf(Value::Bool(v)))
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<Node, E> {
        Ok(Node::Leaf(Value::from(v)))
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Node, E> {
        Ok(Node::Leaf(Value::from(v)))
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Node, E> {
        Ok(Node::Leaf(Value::from(v)))
    }

    fn visit_str<E: de::Error>(self, v: &str) -> Result<Node, E> {
        Ok(Node::Leaf(Value::String(v.to_string())))
    }

    fn visit_unit<E: de::Error>(self) -> Result<Node, E> {
        Ok(Node::Leaf(Value::Null))
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Node, A::Error> {
        let mut items = Vec::new();
        while let Some(node) = seq.next_element::<Node>()? {
            items.push(node.into_value());
        }
        Ok(Node::Leaf(Value::Array(items)))
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Node, A::Error> {
        let mut fields = Vec::new();
        while let Some((key, node)) = map.next_entry::<String, Node>()? {
            fields.push((key, node));
        }
        Ok(Node::Object(fields))
    }
}

/// Every leaf that differs between the documents `a` and `b` (JSON text), in `a`'s
/// order, then fields only `b` has; a side that lacks a field shows null.
pub fn changes(a: &str, b: &str) -> Result<Vec<Change>, serde_json::Error> {
    let a: Node = serde_json::from_str(a)?;
    let b: Node = serde_json::from_str(b)?;
    let mut out = Vec::new();
    walk("", Some(&a), Some(&b), &mut out);
    Ok(out)
}

fn walk(path: &str, a: Option<&Node>, b: Option<&Node>, out: &mut Vec<Change>) {
    match (a, b) {
        (Some(Node::Object(a_fields)), Some(Node::Object(b_fields)))
            if !WHOLE_VALUES.contains(&path) =>
        {
            let join = |key: &str| {
                if path.is_empty() {
                    key.to_string()
                } else {
                    format!("{path}.{key}")
                }
            };
            for (key, a_node) in a_fields {
                walk(&join(key), Some(a_node), b.and_then(|b| b.field(key)), out);
            }
            for (key, b_node) in b_fields {
                if a.and_then(|a| a.field(key)).is_none() {
                    walk(&join(key), None, Some(b_node), out);
                }
            }
        }
        _ => {
            let a = a.map_or(Value::Null, Node::to_value);
            let b = b.map_or(Value::Null, Node::to_value);
            if a != b {
                out.push(Change {
                    path: path.to_string(),
                    a,
                    b,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paths(a: &str, b: &str) -> Vec<String> {
        changes(a, b).unwrap().into_iter().map(|c| c.path).collect()
    }

    #[test]
    fn equal_documents_have_no_changes() {
        let doc = r#"{"z": 1, "a": {"b": [1, 2], "c": "x"}}"#;
        assert!(paths(doc, doc).is_empty());
    }

    #[test]
    fn changed_leaves_come_in_document_order_with_both_values() {
        let a = r#"{"z": 1, "a": {"c": 2e-12, "b": [[0, 1]]}, "m": true}"#;
        let b = r#"{"z": 1, "a": {"c": 4e-12, "b": [[0, 1], [2, 3]]}, "m": false}"#;
        let found = changes(a, b).unwrap();
        let listed: Vec<&str> = found.iter().map(|c| c.path.as_str()).collect();
        assert_eq!(listed, ["a.c", "a.b", "m"]);
        assert_eq!(found[0].a, serde_json::json!(2e-12));
        assert_eq!(found[0].b, serde_json::json!(4e-12));
        assert_eq!(found[1].b, serde_json::json!([[0, 1], [2, 3]]));
    }

    #[test]
    fn feedforward_is_one_value_and_missing_fields_are_null() {
        let a = r#"{"controller": {"feedforward": "auto"}}"#;
        let b = r#"{"controller": {"feedforward": {"table": [[3000, 0.001]]}}, "new": 1}"#;
        let found = changes(a, b).unwrap();
        assert_eq!(found.len(), 2);
        assert_eq!(found[0].path, "controller.feedforward");
        assert_eq!(found[0].b, serde_json::json!({"table": [[3000, 0.001]]}));
        assert_eq!(found[1].path, "new");
        assert_eq!(found[1].a, Value::Null);
        let table = r#"{"controller": {"feedforward": {"table": [[3000, 0.002]]}}}"#;
        assert_eq!(paths(b, table), ["controller.feedforward", "new"]);
    }
}
