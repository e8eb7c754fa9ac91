//! The SQLite catalogue: one row per capture (its [`CaptureMeta`] as JSON plus the columns
//! searched on), for listing and search. The folders are the truth for finished captures;
//! the catalogue is rebuilt from them where they disagree (see `reconcile`).

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use rusqlite::{Connection, OptionalExtension, params};

use super::{CaptureId, CaptureMeta, Error, Timestamp};
use crate::record::CaptureState;

type Result<T> = std::result::Result<T, Error>;

/// Most captures one [`ListQuery`] returns.
pub const MAX_LIST_LIMIT: usize = 1000;

/// Which captures to list, newest first.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ListQuery {
    /// Only captures with this tag.
    pub tag: Option<String>,
    /// Only captures created at or after this time.
    pub since: Option<Timestamp>,
    /// Only captures in this state.
    pub state: Option<CaptureState>,
    /// Page size, 1 to [`MAX_LIST_LIMIT`] (0 means 50); larger values are cut.
    pub limit: usize,
    /// Where the previous page ended ([`Page::next`]).
    pub cursor: Option<Cursor>,
}

/// One page of a listing.
#[derive(Clone, Debug, PartialEq)]
pub struct Page {
    /// The captures, newest first.
    pub items: Vec<CaptureMeta>,
    /// The cursor for the next page; none on the last page.
    pub next: Option<Cursor>,
}

/// An opaque position in a listing (`<created unix ms>.<id>`); pass it back unchanged.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Cursor {
    created_ms: i64,
    id: CaptureId,
}

impl fmt::Display for Cursor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.created_ms, self.id)
    }
}

impl FromStr for Cursor {
    type Err = Error;
    fn from_str(s: &str) -> Result<Cursor> {
        let bad = || Error::InvalidCursor(s.chars().take(80).collect());
        let (ms, id) = s.split_once('.').ok_or_else(bad)?;
        Ok(Cursor {
            created_ms: ms.parse().map_err(|_| bad())?,
            id: CaptureId::parse(id).map_err(|_| bad())?,
        })
    }
}

/// The catalogue database.
pub(crate) struct Catalog {
    conn: Connection,
    path: PathBuf,
}

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS captures (
    id         TEXT PRIMARY KEY NOT NULL,
    tag        TEXT,
    state      TEXT NOT NULL,
    created_ms INTEGER NOT NULL,
    meta       TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS captures_created ON captures (created_ms, id);
CREATE INDEX IF NOT EXISTS captures_tag ON captures (tag, created_ms, id);
PRAGMA user_version = 1;
";

/// A catalogue row that does not decode.
pub(crate) struct BadRow {
    /// Its id column.
    pub(crate) id: String,
    /// Its meta column, as stored.
    pub(crate) json: String,
    /// Why it cannot be used.
    pub(crate) why: String,
}

impl Catalog {
    /// Opens (creating) the catalogue at `path`.
    pub(crate) fn open(path: &Path) -> Result<Catalog> {
        let conn = Connection::open(path)?;
        // WAL keeps readers off the writer's back; FULL makes each commit survive power loss.
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "FULL")?;
        conn.busy_timeout(std::time::Duration::from_secs(5))?;
        conn.execute_batch(SCHEMA)?;
        Ok(Catalog {
            conn,
            path: path.to_owned(),
        })
    }

    fn decode(&self, json: &str) -> Result<CaptureMeta> {
        serde_json::from_str(json).map_err(|source| Error::Meta {
            path: self.path.clone(),
            source,
        })
    }

    /// Adds a row; false if the id is taken.
    pub(crate) fn insert(&self, meta: &CaptureMeta) -> Result<bool> {
        let n = self.conn.execute(
            "INSERT OR IGNORE INTO captures (id, tag, state, created_ms, meta) VALUES (?1, ?2, ?3, ?4, ?5)",
            params![
                meta.id.as_str(),
                meta.tag,
                meta.state.as_str(),
                meta.timings.created.unix_ms(),
                json(meta)?,
            ],
        )?;
        Ok(n == 1)
    }

    /// Writes a row, adding it if missing.
    pub(crate) fn put(&self, meta: &CaptureMeta) -> Result<()> {
        self.conn.execute(
            "INSERT INTO captures (id, tag, state, created_ms, meta) VALUES (?1, ?2, ?3, ?4, ?5)
             ON CONFLICT (id) DO UPDATE SET tag = ?2, state = ?3, created_ms = ?4, meta = ?5",
            params![
                meta.id.as_str(),
                meta.tag,
                meta.state.as_str(),
                meta.timings.created.unix_ms(),
                json(meta)?,
            ],
        )?;
        Ok(())
    }

    /// One row.
    pub(crate) fn get(&self, id: &CaptureId) -> Result<Option<CaptureMeta>> {
        let json: Option<String> = self
            .conn
            .query_row(
                "SELECT meta FROM captures WHERE id = ?1",
                [id.as_str()],
                |r| r.get(0),
            )
            .optional()?;
        json.map(|j| self.decode(&j)).transpose()
    }

    /// Removes a row; false if there was none.
    pub(crate) fn delete(&self, id: &CaptureId) -> Result<bool> {
        Ok(self
            .conn
            .execute("DELETE FROM captures WHERE id = ?1", [id.as_str()])?
            == 1)
    }

    /// Every row that decodes, and the others.
    pub(crate) fn all(&self) -> Result<(Vec<CaptureMeta>, Vec<BadRow>)> {
        let mut stmt = self.conn.prepare("SELECT id, meta FROM captures")?;
        let rows = stmt.query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, String>(1)?)))?;
        let (mut good, mut bad) = (Vec::new(), Vec::new());
        for r in rows {
            let (id, json) = r?;
            match self.decode(&json) {
                Ok(m) if m.id.as_str() == id => good.push(m),
                Ok(m) => bad.push(BadRow {
                    why: format!("the row's meta names {}", m.id),
                    id,
                    json,
                }),
                Err(e) => bad.push(BadRow {
                    why: e.to_string(),
                    id,
                    json,
                }),
            }
        }
        Ok((good, bad))
    }

    /// Removes the row of `id` (given as text: it may not parse).
    pub(crate) fn delete_raw(&self, id: &str) -> Result<()> {
        self.conn
            .execute("DELETE FROM captures WHERE id = ?1", [id])?;
        Ok(())
    }

    /// How many captures are in each state (states with none are left out).
    pub(crate) fn count_by_state(&self) -> Result<Vec<(CaptureState, u64)>> {
        let mut stmt = self
            .conn
            .prepare_cached("SELECT state, COUNT(*) FROM captures GROUP BY state")?;
        let rows = stmt.query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, i64>(1)?)))?;
        let mut out = Vec::new();
        for r in rows {
            let (state, n) = r?;
            // A state this build does not know is skipped rather than failing the count.
            if let Ok(s) = state.parse() {
                out.push((s, n.max(0) as u64));
            }
        }
        Ok(out)
    }

    /// One page of a listing.
    pub(crate) fn list(&self, q: &ListQuery) -> Result<Page> {
        let limit = match q.limit {
            0 => 50,
            n => n.min(MAX_LIST_LIMIT),
        };
        let mut stmt = self.conn.prepare_cached(
            "SELECT meta FROM captures
             WHERE (?1 IS NULL OR tag = ?1)
               AND (?2 IS NULL OR created_ms >= ?2)
               AND (?3 IS NULL OR state = ?3)
               AND (?4 IS NULL OR created_ms < ?4 OR (created_ms = ?4 AND id < ?5))
             ORDER BY created_ms DESC, id DESC
             LIMIT ?6",
        )?;
        let rows = stmt.query_map(
            params![
                q.tag,
                q.since.map(|t| t.unix_ms()),
                q.state.map(|s| s.as_str()),
                q.cursor.as_ref().map(|c| c.created_ms),
                q.cursor.as_ref().map(|c| c.id.as_str()),
                (limit + 1) as i64,
            ],
            |r| r.get::<_, String>(0),
        )?;
        let mut items = Vec::new();
        for r in rows {
            items.push(self.decode(&r?)?);
        }
        let next = if items.len() > limit {
            items.truncate(limit);
            items.last().map(|m| Cursor {
                created_ms: m.timings.created.unix_ms(),
                id: m.id.clone(),
            })
        } else {
            None
        };
        Ok(Page { items, next })
    }
}

fn json(meta: &CaptureMeta) -> Result<String> {
    let v = meta.to_checked_json(false)?;
    Ok(String::from_utf8(v).expect("serde_json writes UTF-8"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{CaptureRequest, Trigger};

    fn meta(id: &str, ms: i64, tag: Option<&str>) -> CaptureMeta {
        let req = CaptureRequest {
            tag: tag.map(str::to_owned),
            ..Default::default()
        };
        CaptureMeta::new(
            CaptureId::parse(id).unwrap(),
            req,
            Trigger::Http,
            Timestamp::from_unix_ms(ms),
        )
    }

    #[test]
    fn list_pages_filters_and_orders() {
        let d = tempfile::tempdir().unwrap();
        let c = Catalog::open(&d.path().join("c.sqlite3")).unwrap();
        for k in 0..7i64 {
            let tag = if k % 2 == 0 { Some("even") } else { None };
            assert!(
                c.insert(&meta(&format!("c{k}"), 1000 + k / 2, tag))
                    .unwrap()
            );
        }
        assert!(!c.insert(&meta("c0", 5, None)).unwrap());
        // Pages of 3, newest first; ties on time broken by id.
        let mut seen = Vec::new();
        let mut cursor = None;
        loop {
            let p = c
                .list(&ListQuery {
                    limit: 3,
                    cursor: cursor.clone(),
                    ..Default::default()
                })
                .unwrap();
            seen.extend(p.items.iter().map(|m| m.id.to_string()));
            match p.next {
                Some(n) => cursor = Some(n.to_string().parse().unwrap()),
                None => break,
            }
        }
        assert_eq!(seen, ["c6", "c5", "c4", "c3", "c2", "c1", "c0"]);
        let p = c
            .list(&ListQuery {
                tag: Some("even".into()),
                since: Some(Timestamp::from_unix_ms(1001)),
                ..Default::default()
            })
            .unwrap();
        let ids: Vec<_> = p.items.iter().map(|m| m.id.to_string()).collect();
        assert_eq!(ids, ["c6", "c4", "c2"]);
        assert!(p.next.is_none());
        let mut counts = c.count_by_state().unwrap();
        counts.sort_by_key(|(s, _)| s.as_str());
        assert_eq!(counts, [(CaptureState::Queued, 7)]);
        assert!("x.c1".parse::<Cursor>().is_err());
        assert!("12.../x".parse::<Cursor>().is_err());
    }
}
