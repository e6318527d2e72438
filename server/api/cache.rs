//! A bounded in-memory cache of deterministic responses (`/api/design`, `/api/surfaces`, `/api/lmi`,
//! `/api/delay`).
//!
//! **Key.** The route plus the *canonical* request: the body parsed as JSON and written back
//! with every object's members sorted by name and no whitespace ([`canonical_json`]), so two
//! bodies that differ only in member order or spacing share an entry. A number keeps the
//! spelling serde_json gives it (`1` and `1.0` are different keys: a miss, never a wrong hit).
//!
//! **What is cached.** A successful response body as the JSON text it is served as (written
//! once from the computed document, no intermediate `serde_json::Value`), with
//! `"cached": false` first among its members; a hit returns it with `"cached": true`. These endpoints compute the same answer for the same request
//! (Route B's starts come from the request's seed; the parallel interval searches are
//! deterministic, `tests/delay.rs`), except the measured times (`*_ms`), which a hit reports
//! as they were measured when the entry was made. Errors are never cached, nor is anything
//! that writes a recording (`/api/simulate`, `/api/jobs`).
//!
//! **Bounds.** At most [`CacheLimits::entries`] entries and [`CacheLimits::bytes`] bytes of
//! keys and bodies; the least recently used entry goes first. `entries = 0` turns it off.

use std::collections::HashMap;
use std::sync::Mutex;

use serde_json::Value;

/// `body` (the JSON text of an object) with `"cached": <cached>` as its first member; any
/// other text unchanged.
fn mark(body: &str, cached: bool) -> String {
    let member = if cached { "\"cached\":true" } else { "\"cached\":false" };
    match body.strip_prefix('{') {
        Some(rest) if rest.trim_start().starts_with('}') => format!("{{{member}}}"),
        Some(rest) => format!("{{{member},{rest}"),
        None => body.to_string(),
    }
}

/// Size of the response cache. Default 256 entries, 64 MiB.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CacheLimits {
    /// Most entries kept (0 = no cache). Default 256.
    pub entries: usize,
    /// Most bytes of keys and serialised bodies kept. Default 64 MiB.
    pub bytes: usize,
}

impl Default for CacheLimits {
    fn default() -> Self {
        Self { entries: 256, bytes: 64 << 20 }
    }
}

struct Entry {
    /// The body's JSON text, without the `cached` member.
    body: String,
    size: usize,
    last_used: u64,
}

struct State {
    map: HashMap<String, Entry>,
    bytes: usize,
    clock: u64,
    hits: u64,
    misses: u64,
}

/// The cache (one per server, in [`super::AppState`]).
pub struct ResponseCache {
    limits: CacheLimits,
    state: Mutex<State>,
}

/// Hits, misses and size, for `/api/health`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct CacheStats {
    /// Entries held.
    pub entries: usize,
    /// Bytes held (keys and bodies).
    pub bytes: usize,
    /// Requests answered from the cache since start.
    pub hits: u64,
    /// Cacheable requests computed since start.
    pub misses: u64,
}

impl ResponseCache {
    /// An empty cache with these limits.
    pub fn new(limits: CacheLimits) -> Self {
        Self { limits, state: Mutex::new(State { map: HashMap::new(), bytes: 0, clock: 0, hits: 0, misses: 0 }) }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        // A panic while holding the lock leaves a consistent map (every mutation below is
        // completed before anything can panic), so a poisoned lock is still usable.
        self.state.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The cached body for `key`, marked `"cached": true`, or `None` (counted as a miss).
    pub fn get(&self, key: &str) -> Option<String> {
        if self.limits.entries == 0 {
            return None;
        }
        let mut st = self.lock();
        st.clock += 1;
        let now = st.clock;
        let hit = st.map.get_mut(key).map(|e| {
            e.last_used = now;
            mark(&e.body, true)
        });
        if hit.is_some() {
            st.hits += 1;
        } else {
            st.misses += 1;
        }
        hit
    }

    /// Keep `body` (a response's JSON text, without `cached`) under `key`, evicting the least
    /// recently used entries to stay within the limits, and return it marked
    /// `"cached": false`.
    pub fn insert(&self, key: String, body: String) -> String {
        let served = mark(&body, false);
        if self.limits.entries == 0 {
            return served;
        }
        let size = key.len() + served.len();
        if size > self.limits.bytes {
            return served;
        }
        let mut st = self.lock();
        st.clock += 1;
        let last_used = st.clock;
        if let Some(old) = st.map.insert(key, Entry { body, size, last_used }) {
            st.bytes -= old.size;
        }
        st.bytes += size;
        while st.map.len() > self.limits.entries || st.bytes > self.limits.bytes {
            let Some(oldest) = st.map.iter().min_by_key(|(_, e)| e.last_used).map(|(k, _)| k.clone()) else { break };
            if let Some(e) = st.map.remove(&oldest) {
                st.bytes -= e.size;
            }
        }
        served
    }

    /// Entries, bytes, hits and misses.
    pub fn stats(&self) -> CacheStats {
        let st = self.lock();
        CacheStats { entries: st.map.len(), bytes: st.bytes, hits: st.hits, misses: st.misses }
    }
}

/// `route` + the canonical JSON of `body` (see the module doc), or `None` if the body is not
/// JSON (the handler's own parse then reports the error).
pub fn key(route: &str, body: &[u8]) -> Option<String> {
    let v: Value = serde_json::from_slice(body).ok()?;
    let mut out = String::with_capacity(body.len() + route.len() + 1);
    out.push_str(route);
    out.push(' ');
    canonical_json(&v, &mut out);
    Some(out)
}

/// Write `v` with every object's members sorted by name, without whitespace.
pub fn canonical_json(v: &Value, out: &mut String) {
    match v {
        Value::Object(m) => {
            let mut members: Vec<_> = m.iter().collect();
            members.sort_by(|a, b| a.0.cmp(b.0));
            out.push('{');
            for (i, (k, val)) in members.into_iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                out.push_str(&Value::String(k.clone()).to_string());
                out.push(':');
                canonical_json(val, out);
            }
            out.push('}');
        }
        Value::Array(a) => {
            out.push('[');
            for (i, val) in a.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                canonical_json(val, out);
            }
            out.push(']');
        }
        scalar => out.push_str(&scalar.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn member_order_and_spacing_do_not_change_the_key() {
        let a = key("/api/lmi", br#"{"criterion": "observer_17", "J": [[-1]], "Jd": [[0.1]]}"#);
        let b = key("/api/lmi", br#"{"Jd":[[0.1]],"J":[[-1]],"criterion":"observer_17"}"#);
        assert_eq!(a, b);
        assert_eq!(a.as_deref(), Some(r#"/api/lmi {"J":[[-1]],"Jd":[[0.1]],"criterion":"observer_17"}"#));
        assert_ne!(a, key("/api/delay", br#"{"Jd":[[0.1]],"J":[[-1]],"criterion":"observer_17"}"#));
        assert_eq!(key("/api/lmi", b"{not json"), None);
    }

    fn parsed(text: Option<String>) -> Option<Value> {
        text.map(|t| serde_json::from_str(&t).expect("the served text is JSON"))
    }

    #[test]
    fn hits_are_marked_and_the_oldest_entry_goes_first() {
        let c = ResponseCache::new(CacheLimits { entries: 2, bytes: 1 << 20 });
        assert_eq!(c.get("a"), None);
        assert_eq!(c.insert("a".into(), r#"{"x":1}"#.into()), r#"{"cached":false,"x":1}"#);
        c.insert("b".into(), r#"{"x":2}"#.into());
        assert_eq!(parsed(c.get("a")), Some(json!({"x": 1, "cached": true})));
        c.insert("c".into(), r#"{"x":3}"#.into()); // evicts b, the least recently used
        assert_eq!(c.get("b"), None);
        assert!(c.get("a").is_some() && c.get("c").is_some());
        let s = c.stats();
        assert_eq!((s.entries, s.hits, s.misses), (2, 3, 2));
    }

    #[test]
    fn the_mark_is_a_member_of_any_object() {
        assert_eq!(mark("{}", true), r#"{"cached":true}"#);
        assert_eq!(mark("{ }", false), r#"{"cached":false}"#);
        assert_eq!(mark(r#"{"a":{"b":[1,2]}}"#, true), r#"{"cached":true,"a":{"b":[1,2]}}"#);
        assert_eq!(mark("[1]", true), "[1]", "not an object: unchanged");
    }

    #[test]
    fn the_byte_bound_holds_and_zero_entries_turns_it_off() {
        let c = ResponseCache::new(CacheLimits { entries: 100, bytes: 40 });
        c.insert("k1".into(), r#"{"v":"0123456789"}"#.into()); // 2 + 33 bytes
        c.insert("k2".into(), r#"{"v":"0123456789"}"#.into());
        let s = c.stats();
        assert_eq!(s.entries, 1);
        assert!(s.bytes <= 40);
        let off = ResponseCache::new(CacheLimits { entries: 0, bytes: 1 << 20 });
        assert_eq!(off.insert("k".into(), "{}".into()), r#"{"cached":false}"#);
        assert_eq!(off.get("k"), None);
    }
}
