//! Recipes: the typed field lists that give data packages their meaning.

use crate::error::CodecError;
use crate::package::{Package, SetupAnswer};
use crate::types::{FieldType, Value};

/// A recipe the controller accepted: its id and its fields in wire order.
#[derive(Debug, Clone, PartialEq)]
pub struct Recipe {
    pub id: u8,
    pub fields: Vec<(String, FieldType)>,
}

impl Recipe {
    /// The recipe from a setup request's names and the controller's reply. A
    /// NOT_FOUND or IN_USE answer, a reply of another length or recipe id 0 is an
    /// error that names the fields concerned.
    pub fn from_setup(names: &[String], recipe_id: u8, answers: &[SetupAnswer]) -> Result<Self, CodecError> {
        let error = |what: String| CodecError::Recipe { recipe_id, what };
        if names.len() != answers.len() {
            return Err(error(format!("{} fields requested but {} answers came back", names.len(), answers.len())));
        }
        let refused: Vec<String> = names
            .iter()
            .zip(answers)
            .filter_map(|(n, a)| match a {
                SetupAnswer::NotFound => Some(format!("{n} (NOT_FOUND: the controller has no such field)")),
                SetupAnswer::InUse => {
                    Some(format!("{n} (IN_USE: another RTDE client or a fieldbus adapter writes it)"))
                }
                SetupAnswer::Type(_) => None,
            })
            .collect();
        if !refused.is_empty() {
            return Err(error(format!("refused {}", refused.join(", "))));
        }
        if recipe_id == 0 {
            return Err(error("the controller returned recipe id 0 (rejected) without naming a field".into()));
        }
        let fields = names
            .iter()
            .zip(answers)
            .map(|(n, a)| match a {
                SetupAnswer::Type(t) => (n.clone(), *t),
                _ => unreachable!("refusals returned above"),
            })
            .collect();
        Ok(Self { id: recipe_id, fields })
    }

    /// Bytes of one data package's fields.
    pub fn payload_len(&self) -> usize {
        self.fields.iter().map(|(_, t)| t.wire_size()).sum()
    }

    /// A data package carrying `values`, which must match the fields' types in order.
    pub fn encode(&self, values: &[Value]) -> Result<Package, CodecError> {
        let error = |what: String| CodecError::Recipe { recipe_id: self.id, what };
        if values.len() != self.fields.len() {
            return Err(error(format!("{} values for {} fields", values.len(), self.fields.len())));
        }
        let mut payload = Vec::with_capacity(self.payload_len());
        for ((name, t), v) in self.fields.iter().zip(values) {
            if v.field_type() != *t {
                return Err(error(format!("field {name} is {} but the value is {}", t.name(), v.field_type().name())));
            }
            v.write(&mut payload);
        }
        Ok(Package::Data { recipe_id: self.id, payload })
    }

    /// The values of a data package of this recipe.
    pub fn decode(&self, recipe_id: u8, payload: &[u8]) -> Result<Vec<Value>, CodecError> {
        if recipe_id != self.id {
            return Err(CodecError::Recipe {
                recipe_id,
                what: format!("a data package of recipe {recipe_id} read as recipe {}", self.id),
            });
        }
        if payload.len() != self.payload_len() {
            return Err(CodecError::Recipe {
                recipe_id,
                what: format!(
                    "{} payload bytes, the recipe's {} fields take {}",
                    payload.len(),
                    self.fields.len(),
                    self.payload_len()
                ),
            });
        }
        let mut at = 0;
        Ok(self
            .fields
            .iter()
            .map(|(_, t)| {
                let v = Value::read(*t, &payload[at..at + t.wire_size()]);
                at += t.wire_size();
                v
            })
            .collect())
    }
}
