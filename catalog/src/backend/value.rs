//! Values bound to statements and read back from rows, the same on both databases.

use crate::{CatalogError, Result};

/// One parameter or one cell of a result row.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// SQL `NULL`.
    Null,
    /// A whole number (SQLite `INTEGER`, PostgreSQL `smallint`/`integer`/`bigint`).
    Integer(i64),
    /// A real number (SQLite `REAL`, PostgreSQL `real`/`double precision`).
    Real(f64),
    /// Text.
    Text(String),
    /// A truth value: PostgreSQL's `boolean`; SQLite stores it as 0 or 1.
    Bool(bool),
    /// Bytes (only ever read, by ad-hoc SQL).
    Blob(Vec<u8>),
}

impl Value {
    /// The value as ad-hoc SQL shows it in JSON: numbers, text and booleans as themselves,
    /// blobs by size.
    pub fn to_json(&self) -> serde_json::Value {
        match self {
            Value::Null => serde_json::Value::Null,
            Value::Integer(v) => (*v).into(),
            Value::Real(v) => (*v).into(),
            Value::Text(t) => t.clone().into(),
            Value::Bool(b) => (*b).into(),
            Value::Blob(b) => format!("<{} bytes>", b.len()).into(),
        }
    }

    fn kind(&self) -> &'static str {
        match self {
            Value::Null => "NULL",
            Value::Integer(_) => "an integer",
            Value::Real(_) => "a real number",
            Value::Text(_) => "text",
            Value::Bool(_) => "a boolean",
            Value::Blob(_) => "bytes",
        }
    }
}

/// Something that can be bound as a statement parameter.
pub trait ToValue {
    /// The parameter value.
    fn to_value(&self) -> Value;
}

impl<T: ToValue + ?Sized> ToValue for &T {
    fn to_value(&self) -> Value {
        (**self).to_value()
    }
}

impl ToValue for Value {
    fn to_value(&self) -> Value {
        self.clone()
    }
}

impl ToValue for str {
    fn to_value(&self) -> Value {
        Value::Text(self.to_string())
    }
}

impl ToValue for String {
    fn to_value(&self) -> Value {
        Value::Text(self.clone())
    }
}

impl ToValue for i64 {
    fn to_value(&self) -> Value {
        Value::Integer(*self)
    }
}

impl ToValue for u32 {
    fn to_value(&self) -> Value {
        Value::Integer(i64::from(*self))
    }
}

impl ToValue for f64 {
    fn to_value(&self) -> Value {
        Value::Real(*self)
    }
}

impl ToValue for bool {
    fn to_value(&self) -> Value {
        Value::Bool(*self)
    }
}

impl<T: ToValue> ToValue for Option<T> {
    fn to_value(&self) -> Value {
        self.as_ref().map_or(Value::Null, ToValue::to_value)
    }
}

/// Something a cell can be read as. A cell of another kind is an error naming both.
pub trait FromValue: Sized {
    /// Converts the cell.
    fn from_value(v: &Value) -> Result<Self>;
}

fn mismatch<T>(v: &Value, want: &str) -> Result<T> {
    Err(CatalogError::Value(format!(
        "expected {want} in a catalog column, found {}",
        v.kind()
    )))
}

impl FromValue for Value {
    fn from_value(v: &Value) -> Result<Self> {
        Ok(v.clone())
    }
}

impl FromValue for String {
    fn from_value(v: &Value) -> Result<Self> {
        match v {
            Value::Text(t) => Ok(t.clone()),
            other => mismatch(other, "text"),
        }
    }
}

impl FromValue for i64 {
    fn from_value(v: &Value) -> Result<Self> {
        match v {
            Value::Integer(i) => Ok(*i),
            Value::Bool(b) => Ok(i64::from(*b)),
            other => mismatch(other, "an integer"),
        }
    }
}

impl FromValue for u64 {
    fn from_value(v: &Value) -> Result<Self> {
        let i = i64::from_value(v)?;
        u64::try_from(i).or_else(|_| mismatch(v, "a non-negative integer"))
    }
}

impl FromValue for u32 {
    fn from_value(v: &Value) -> Result<Self> {
        let i = i64::from_value(v)?;
        u32::try_from(i).or_else(|_| mismatch(v, "an integer below 2^32"))
    }
}

impl FromValue for f64 {
    fn from_value(v: &Value) -> Result<Self> {
        match v {
            Value::Real(x) => Ok(*x),
            // SQLite hands back whole-valued reals it summed from integers as integers.
            Value::Integer(i) => Ok(*i as f64),
            other => mismatch(other, "a number"),
        }
    }
}

impl FromValue for bool {
    fn from_value(v: &Value) -> Result<Self> {
        match v {
            Value::Bool(b) => Ok(*b),
            Value::Integer(i) => Ok(*i != 0),
            other => mismatch(other, "a boolean"),
        }
    }
}

impl<T: FromValue> FromValue for Option<T> {
    fn from_value(v: &Value) -> Result<Self> {
        match v {
            Value::Null => Ok(None),
            other => T::from_value(other).map(Some),
        }
    }
}

/// One result row.
#[derive(Debug, Clone, PartialEq)]
pub struct Row(pub Vec<Value>);

impl Row {
    /// Column `i` read as `T`.
    pub fn get<T: FromValue>(&self, i: usize) -> Result<T> {
        match self.0.get(i) {
            Some(v) => T::from_value(v),
            None => Err(CatalogError::Value(format!(
                "a catalog row has {} columns, column {i} was asked for",
                self.0.len()
            ))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_read_as_what_they_hold_and_refuse_the_rest() {
        let r = Row(vec![
            Value::Integer(3),
            Value::Null,
            Value::Text("a".into()),
            Value::Bool(true),
            Value::Integer(-1),
        ]);
        assert_eq!(r.get::<i64>(0).unwrap(), 3);
        assert_eq!(r.get::<f64>(0).unwrap(), 3.0);
        assert_eq!(r.get::<Option<String>>(1).unwrap(), None);
        assert_eq!(r.get::<String>(2).unwrap(), "a");
        assert!(r.get::<bool>(3).unwrap());
        assert!(r.get::<String>(0).is_err());
        assert!(r.get::<String>(1).is_err(), "NULL is not text");
        let e = r.get::<u64>(4).unwrap_err().to_string();
        assert!(e.contains("non-negative"), "{e}");
        assert!(r.get::<i64>(9).is_err());
    }

    #[test]
    fn parameters_bind_what_they_are() {
        let name = String::from("x");
        let none: Option<&str> = None;
        let p = crate::params![name, 4i64, 2.5, true, none, Some(7u32)];
        assert_eq!(
            p,
            &[
                Value::Text("x".into()),
                Value::Integer(4),
                Value::Real(2.5),
                Value::Bool(true),
                Value::Null,
                Value::Integer(7)
            ]
        );
    }
}
