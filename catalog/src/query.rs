//! The catalog's filter language, compiled to parameterised SQL.
//!
//! A query is space-separated terms, AND-ed together. A term is `key=v1,v2` (any of the values),
//! `key!=v` or `-key=v` (none of them; unknown values count as "not v"), or a comparison
//! `key>=x`, `key>x`, `key<=x`, `key<x` for numbers and times. `since=DATE` and `until=DATE` bound
//! the start time (a bare date in `until` includes that whole day). Values may be quoted with `"`
//! or `'` to hold spaces or commas. Every value is bound as an SQL parameter: a query containing
//! quotes or `;` is data, never SQL.

use crate::backend::{Dialect, Value};

use fowm_schemas::{EpisodeId, EpisodeStatus, Source, Timestamp};

use crate::{CatalogError, Result};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// Free text compared exactly.
    Text,
    /// One of [`Source`].
    Source,
    /// One of [`EpisodeStatus`].
    Status,
    /// An [`EpisodeId`].
    Id,
    /// true / false / unknown.
    Success,
    /// Whole numbers.
    Int,
    /// Real numbers.
    Real,
    /// Start time; `since`/`until` are its one-sided forms.
    Started,
    Since,
    Until,
    /// Has one of these tags.
    Tag,
    /// Is a member of one of these subsets.
    Subset,
}

struct KeyDef {
    name: &'static str,
    kind: Kind,
    column: &'static str,
}

const KEYS: &[KeyDef] = &[
    KeyDef {
        name: "task",
        kind: Kind::Text,
        column: "task",
    },
    KeyDef {
        name: "source",
        kind: Kind::Source,
        column: "source",
    },
    KeyDef {
        name: "variant",
        kind: Kind::Text,
        column: "variant",
    },
    KeyDef {
        name: "status",
        kind: Kind::Status,
        column: "status",
    },
    KeyDef {
        name: "success",
        kind: Kind::Success,
        column: "success",
    },
    KeyDef {
        name: "operator",
        kind: Kind::Text,
        column: "operator",
    },
    KeyDef {
        name: "robot",
        kind: Kind::Text,
        column: "robot",
    },
    KeyDef {
        name: "run",
        kind: Kind::Text,
        column: "run",
    },
    KeyDef {
        name: "checkpoint",
        kind: Kind::Text,
        column: "checkpoint",
    },
    KeyDef {
        name: "station",
        kind: Kind::Text,
        column: "station",
    },
    KeyDef {
        name: "tag",
        kind: Kind::Tag,
        column: "id",
    },
    KeyDef {
        name: "subset",
        kind: Kind::Subset,
        column: "id",
    },
    KeyDef {
        name: "id",
        kind: Kind::Id,
        column: "id",
    },
    KeyDef {
        name: "length",
        kind: Kind::Int,
        column: "length",
    },
    KeyDef {
        name: "return",
        kind: Kind::Real,
        column: "return",
    },
    KeyDef {
        name: "duration",
        kind: Kind::Real,
        column: "duration_s",
    },
    KeyDef {
        name: "trial",
        kind: Kind::Int,
        column: "trial",
    },
    KeyDef {
        name: "started",
        kind: Kind::Started,
        column: "started_at",
    },
    KeyDef {
        name: "since",
        kind: Kind::Since,
        column: "started_at",
    },
    KeyDef {
        name: "until",
        kind: Kind::Until,
        column: "started_at",
    },
];

/// Every key the language knows, in the order the help lists them.
pub const QUERY_KEYS: &[&str] = &[
    "task",
    "source",
    "variant",
    "status",
    "success",
    "operator",
    "robot",
    "run",
    "checkpoint",
    "station",
    "tag",
    "subset",
    "id",
    "length",
    "return",
    "duration",
    "trial",
    "started",
    "since",
    "until",
];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Op {
    Eq,
    Ne,
    Lt,
    Le,
    Gt,
    Ge,
}

impl Op {
    fn sql(self) -> &'static str {
        match self {
            Op::Eq => "=",
            Op::Ne => "!=",
            Op::Lt => "<",
            Op::Le => "<=",
            Op::Gt => ">",
            Op::Ge => ">=",
        }
    }
}

/// A parsed, checked query. Its SQL is built only from fixed fragments; values travel as
/// parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Query {
    text: String,
    clauses: Vec<Clause>,
    params: Vec<Value>,
}

/// One term's condition: the SQL both dialects read, or, where PostgreSQL has a faster form of
/// the same condition, that form too (with the same placeholders in the same order).
#[derive(Debug, Clone, PartialEq)]
struct Clause {
    common: String,
    postgres: Option<String>,
}

impl Clause {
    fn sql(&self, dialect: Dialect) -> &str {
        match (dialect, &self.postgres) {
            (Dialect::Postgres, Some(pg)) => pg,
            _ => &self.common,
        }
    }
}

impl Query {
    /// The query that matches every episode.
    pub fn all() -> Self {
        Query {
            text: String::new(),
            clauses: Vec::new(),
            params: Vec::new(),
        }
    }

    /// Parses and checks `text`. An unknown key, a malformed term or a value of the wrong kind is
    /// an error that quotes the term and says what would be valid.
    pub fn parse(text: &str) -> Result<Self> {
        let mut q = Query::all();
        q.text = text.trim().to_string();
        for term in tokenize(text)? {
            q.add_term(&term)?;
        }
        Ok(q)
    }

    /// The text the query was parsed from (empty for [`Query::all`]).
    pub fn text(&self) -> &str {
        &self.text
    }

    /// The `WHERE` condition over the `episodes` table (`TRUE` when empty) in `dialect`. Both
    /// dialects select the same episodes; on PostgreSQL a tag term reads the row's own tag list
    /// (kept equal to its rows in `tags` by the server, see the schema's step 5) through its
    /// inverted index, instead of looking each tagged episode up by key.
    pub fn where_sql(&self, dialect: Dialect) -> String {
        if self.clauses.is_empty() {
            "TRUE".to_string()
        } else {
            let parts: Vec<&str> = self.clauses.iter().map(|c| c.sql(dialect)).collect();
            parts.join(" AND ")
        }
    }

    /// The parameters, in the order the `?` placeholders of [`Query::where_sql`] appear.
    pub fn params(&self) -> &[Value] {
        &self.params
    }

    fn add_term(&mut self, term: &Term) -> Result<()> {
        let raw = term.raw();
        let bad = |why: String| CatalogError::Query(format!("query term {raw:?}: {why}"));
        let (negated, key, op, values) = term.split().map_err(|why| bad(why.to_string()))?;
        let def = KEYS.iter().find(|k| k.name == key).ok_or_else(|| {
            bad(format!(
                "unknown key {key:?}; valid keys: {}",
                QUERY_KEYS.join(", ")
            ))
        })?;
        if values.is_empty() || values.iter().any(|v| v.is_empty()) {
            return Err(bad("empty value".into()));
        }
        // `-key!=v` would be a double negative: refuse rather than guess.
        if negated && op != Op::Eq {
            return Err(bad(
                "a leading '-' excludes and takes '=' only (write -key=v)".into(),
            ));
        }
        let exclude = negated || op == Op::Ne;
        let ordered = !matches!(op, Op::Eq | Op::Ne);
        let comparable = matches!(def.kind, Kind::Int | Kind::Real | Kind::Started);
        if ordered && !comparable {
            return Err(bad(format!(
                "{key} takes = or != only; comparisons work on length, return, duration, trial, started"
            )));
        }
        if matches!(def.kind, Kind::Since | Kind::Until) && (op != Op::Eq || negated) {
            return Err(bad(format!("{key} takes = only, e.g. {key}=2026-01-31")));
        }
        if ordered && values.len() > 1 {
            return Err(bad("a comparison takes one value".into()));
        }
        let col = def.column;
        let mut params = Vec::new();
        let mut postgres = None;
        let positive = match def.kind {
            Kind::Text | Kind::Source | Kind::Status | Kind::Id => {
                for v in &values {
                    let v = match def.kind {
                        Kind::Source => v.parse::<Source>().map(|s| s.as_str().to_string()),
                        Kind::Status => v.parse::<EpisodeStatus>().map(|s| s.as_str().to_string()),
                        Kind::Id => v.parse::<EpisodeId>().map(|s| s.to_string()),
                        _ => Ok(v.clone()),
                    }
                    .map_err(|e| bad(e.to_string()))?;
                    params.push(Value::Text(v));
                }
                format!("{col} IN ({})", placeholders(values.len()))
            }
            Kind::Tag | Kind::Subset => {
                let member = if def.kind == Kind::Tag {
                    "seq IN (SELECT seq FROM tags WHERE tag"
                } else {
                    "id IN (SELECT episode_id FROM subset_members WHERE subset"
                };
                params.extend(values.iter().map(|v| Value::Text(v.clone())));
                if def.kind == Kind::Tag {
                    postgres = Some(format!(
                        "tag_list && ARRAY[{}]::text[]",
                        placeholders(values.len())
                    ));
                }
                format!("{member} IN ({}))", placeholders(values.len()))
            }
            Kind::Success => {
                let mut alts = Vec::new();
                for v in &values {
                    alts.push(match v.to_ascii_lowercase().as_str() {
                        "true" | "yes" | "1" => "success = 1",
                        "false" | "no" | "0" => "success = 0",
                        "unknown" | "null" => "success IS NULL",
                        _ => {
                            return Err(bad(format!(
                                "success is true, false or unknown, not {v:?}"
                            )))
                        }
                    });
                }
                format!("({})", alts.join(" OR "))
            }
            Kind::Int | Kind::Real => {
                for v in &values {
                    let n = if def.kind == Kind::Int {
                        v.parse::<i64>().map(Value::Integer).ok()
                    } else {
                        v.parse::<f64>()
                            .ok()
                            .filter(|x| x.is_finite())
                            .map(Value::Real)
                    };
                    params.push(n.ok_or_else(|| bad(format!("{key} needs a number, not {v:?}")))?);
                }
                if ordered {
                    format!("{col} {} ?", op.sql())
                } else {
                    format!("{col} IN ({})", placeholders(values.len()))
                }
            }
            Kind::Started | Kind::Since | Kind::Until => {
                let (t, bare) =
                    Timestamp::parse_date_or_time(&values[0]).map_err(|e| bad(e.to_string()))?;
                let next_day = || {
                    Timestamp::from_unix_micros(t.unix_micros() + 86_400_000_000)
                        .expect("in range")
                        .to_string()
                };
                if values.len() > 1 {
                    return Err(bad(format!("{key} takes one date or time")));
                }
                let effective = match def.kind {
                    Kind::Since => Op::Ge,
                    Kind::Until => Op::Le,
                    _ => op,
                };
                // A bare date names a whole day: `until=D` and `started<=D` include it,
                // `started=D` is that day, `started>D` starts the day after.
                match (effective, bare) {
                    (Op::Eq | Op::Ne, true) => {
                        params.push(Value::Text(t.to_string()));
                        params.push(Value::Text(next_day()));
                        format!("({col} >= ? AND {col} < ?)")
                    }
                    (Op::Le, true) | (Op::Gt, true) => {
                        params.push(Value::Text(next_day()));
                        let o = if effective == Op::Le { "<" } else { ">=" };
                        format!("{col} {o} ?")
                    }
                    (Op::Ne, false) => {
                        params.push(Value::Text(t.to_string()));
                        format!("{col} = ?")
                    }
                    (o, _) => {
                        params.push(Value::Text(t.to_string()));
                        format!("{col} {} ?", o.sql())
                    }
                }
            }
        };
        // Exclusion keeps episodes whose value is unknown: `-operator=ann` still lists episodes
        // without an operator.
        let wrap = |positive: String| {
            if exclude {
                format!("NOT coalesce({positive}, FALSE)")
            } else {
                positive
            }
        };
        self.clauses.push(Clause {
            common: wrap(positive),
            postgres: postgres.map(wrap),
        });
        self.params.extend(params);
        Ok(())
    }
}

fn placeholders(n: usize) -> String {
    vec!["?"; n].join(", ")
}

/// One whitespace-separated term as typed, and its characters each marked with whether it was
/// quoted.
struct Term {
    raw: String,
    chars: Vec<(char, bool)>,
}

impl Term {
    fn raw(&self) -> String {
        self.raw.clone()
    }

    /// Splits into (negated, key, operator, values).
    fn split(&self) -> std::result::Result<(bool, String, Op, Vec<String>), &'static str> {
        let chars = &self.chars;
        let mut i = 0;
        let negated = matches!(chars.first(), Some(('-', false)));
        if negated {
            i += 1;
        }
        let key_start = i;
        while i < chars.len()
            && !chars[i].1
            && (chars[i].0.is_ascii_alphanumeric() || chars[i].0 == '_')
        {
            i += 1;
        }
        let key: String = chars[key_start..i].iter().map(|(c, _)| c).collect();
        let rest = &chars[i..];
        let unquoted = |k: usize| rest.get(k).filter(|(_, q)| !q).map(|(c, _)| *c);
        let (op, len) =
            match (unquoted(0), unquoted(1)) {
                (Some('>'), Some('=')) => (Op::Ge, 2),
                (Some('<'), Some('=')) => (Op::Le, 2),
                (Some('!'), Some('=')) => (Op::Ne, 2),
                (Some('='), _) => (Op::Eq, 1),
                (Some('>'), _) => (Op::Gt, 1),
                (Some('<'), _) => (Op::Lt, 1),
                _ => return Err(
                    "expected key=value, key!=value, -key=value or a comparison such as length>=50",
                ),
            };
        if key.is_empty() {
            return Err("missing key before the operator");
        }
        let mut values = vec![String::new()];
        for &(c, quoted) in &rest[len..] {
            if c == ',' && !quoted {
                values.push(String::new());
            } else {
                values.last_mut().expect("non-empty").push(c);
            }
        }
        Ok((negated, key.to_ascii_lowercase(), op, values))
    }
}

fn tokenize(text: &str) -> Result<Vec<Term>> {
    let mut terms = Vec::new();
    let mut cur: Vec<(char, bool)> = Vec::new();
    let mut start: Option<usize> = None;
    let mut quote: Option<char> = None;
    for (at, c) in text.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => cur.push((c, true)),
            None if c.is_whitespace() => {
                if let Some(s) = start.take() {
                    terms.push(Term {
                        raw: text[s..at].to_string(),
                        chars: std::mem::take(&mut cur),
                    });
                }
                continue;
            }
            None if c == '"' || c == '\'' => quote = Some(c),
            None => cur.push((c, false)),
        }
        start.get_or_insert(at);
    }
    if let Some(s) = start {
        if let Some(q) = quote {
            return Err(CatalogError::Query(format!(
                "query term {:?}: unterminated {q} quote",
                &text[s..]
            )));
        }
        terms.push(Term {
            raw: text[s..].to_string(),
            chars: cur,
        });
    }
    Ok(terms)
}
