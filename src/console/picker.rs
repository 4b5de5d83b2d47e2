//! The plant picker: the running plants as listed ([`Picker`]), what its keys do
//! ([`Picker::key`]), how a plant is described ([`describe`]) and why a listing failed
//! ([`PlantListError`]).
//!
//! Pure: `app` opens it, asks the shell for the list and confirms a switch. Its keys are its
//! own and are shown in its hint line, [`HINT`]; only the all-stop of the keymap reaches past it.
//! Each plant takes two lines: name, kind, pace, who started it (user@host, pid) and when; then
//! its profile and who holds its lease, as the plant itself publishes them (`alc_plant::ipc`
//! discovery). A switch to a plant another user started, or whose lease another console holds,
//! names that in the confirmation ([`Picker::warning`]).

use std::sync::Arc;

use alc_plant::ipc::{IpcError, PlantAbout, PlantEntry};
use crossterm::event::{KeyCode, KeyEvent};

/// The picker's keys, as its last line shows them.
pub const HINT: &str = "1-9/Enter pick · r refresh · Esc close";

/// Why the running plants could not be listed. Cheap to clone (the shell hands it to the
/// loop); two are equal when they say the same.
#[derive(Debug, Clone, thiserror::Error)]
#[error(transparent)]
pub struct PlantListError(Arc<IpcError>);

impl From<IpcError> for PlantListError {
    fn from(e: IpcError) -> Self {
        PlantListError(Arc::new(e))
    }
}

impl PartialEq for PlantListError {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0) || self.0.to_string() == other.0.to_string()
    }
}

/// A listing of the running plants, as the shell answers it.
pub type PlantList = Result<Vec<PlantEntry>, PlantListError>;

/// What a key did to the picker.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PickerInput {
    /// The picker stays open.
    Stay,
    /// Esc or `q`: close it.
    Close,
    /// `r`: list the plants again.
    Refresh,
    /// A digit or Enter picked this plant.
    Choose(String),
}

/// The plant picker.
#[derive(Debug, Clone, PartialEq)]
pub struct Picker {
    /// `None` while the listing runs.
    pub entries: Option<PlantList>,
    pub selected: usize,
}

impl Picker {
    /// A picker waiting for its listing.
    pub fn new() -> Self {
        Picker {
            entries: None,
            selected: 0,
        }
    }

    /// The listing arrived; the plant `current` is preselected when it is listed.
    pub fn listed(&mut self, list: PlantList, current: Option<&str>) {
        if let (Ok(l), Some(cur)) = (&list, current) {
            self.selected = l.iter().position(|e| e.name == cur).unwrap_or(0);
        }
        self.entries = Some(list);
    }

    /// One key: ↓/`j` and ↑/`k` move, `1`–`9` and Enter pick, `r` lists again, Esc/`q` close.
    pub fn key(&mut self, k: KeyEvent) -> PickerInput {
        let list = match &self.entries {
            Some(Ok(l)) => l.as_slice(),
            _ => &[],
        };
        let n = list.len();
        let chosen = match k.code {
            KeyCode::Esc | KeyCode::Char('q') => return PickerInput::Close,
            KeyCode::Down | KeyCode::Char('j') if n > 0 => {
                self.selected = (self.selected + 1) % n;
                None
            }
            KeyCode::Up | KeyCode::Char('k') if n > 0 => {
                self.selected = (self.selected + n - 1) % n;
                None
            }
            KeyCode::Char('r') => {
                self.entries = None;
                return PickerInput::Refresh;
            }
            KeyCode::Char(c @ '1'..='9') if (c as usize - '1' as usize) < n => {
                self.selected = c as usize - '1' as usize;
                Some(self.selected)
            }
            KeyCode::Enter if n > 0 => Some(self.selected),
            _ => None,
        };
        match chosen.and_then(|i| list.get(i)) {
            Some(e) => PickerInput::Choose(e.name.clone()),
            None => PickerInput::Stay,
        }
    }
}

impl Picker {
    /// What a switch to `name` must warn of: a plant another user than `user` started, a
    /// lease another console holds. `None` when there is nothing to say.
    pub fn warning(&self, name: &str, user: &str) -> Option<String> {
        let Some(Ok(list)) = &self.entries else {
            return None;
        };
        let e = list.iter().find(|e| e.name == name)?;
        let mut notes = Vec::new();
        match &e.about {
            Some(a) => {
                if a.user != user {
                    notes.push(format!(
                        "'{name}' was started by another user: {}@{} (pid {})",
                        a.user, a.host, a.pid
                    ));
                }
                if let Some(h) = &a.holder {
                    notes.push(format!("its lease is held by {h}: you will only observe"));
                }
            }
            None if e.controlled => {
                notes.push("another console holds its lease: you will only observe".into());
            }
            None => notes.push(format!("'{name}' does not say who started it")),
        }
        (!notes.is_empty()).then(|| notes.join("; "))
    }
}

/// The two lines of a plant in the picker:
/// `sim-42  sim realtime  leased alice@rig-pc pid 4242` and
/// `since 2026-12-15 14:02 UTC · bearing soft · lease bob@desk pid 77` (or `lease free`).
pub fn describe(e: &PlantEntry) -> (String, String) {
    let head = format!(
        "{:<16} {:<4} {:<9} {:<6}",
        e.name,
        e.kind.to_string(),
        e.pace.to_string(),
        if e.controlled { "leased" } else { "free" }
    );
    match &e.about {
        Some(PlantAbout {
            user,
            host,
            pid,
            started_unix_s,
            profile,
            holder,
        }) => {
            let lease = holder
                .as_ref()
                .map_or("lease free".to_string(), |h| format!("lease {h}"));
            let profile = if profile.is_empty() { "—" } else { profile };
            (
                format!("{head} {user}@{host} pid {pid}"),
                format!("since {} · {profile} · {lease}", utc(*started_unix_s)),
            )
        }
        None => (
            format!("{head} pid {}", e.pid),
            format!(
                "(no about record) · lease {}",
                if e.controlled { "held" } else { "free" }
            ),
        ),
    }
}

/// Seconds since the Unix epoch as `YYYY-MM-DD HH:MM UTC` (the civil calendar, proleptic
/// Gregorian).
pub fn utc(unix_s: u64) -> String {
    // `2026-12-15 15:04:05` without its seconds.
    let mut t = super::results::utc(unix_s as f64);
    t.truncate(16);
    format!("{t} UTC")
}

impl Default for Picker {
    fn default() -> Self {
        Picker::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::console::app::{Conn, Effect, Msg, Overlay, Pending, update};
    use crate::console::fixtures::{code, entry, key_msg, live};

    #[test]
    fn switching_plants_stops_the_old_one_first() {
        let mut app = live();
        assert_eq!(update(&mut app, key_msg('p')), vec![Effect::ListPlants]);
        update(
            &mut app,
            Msg::PlantList(Ok(vec![entry("other"), entry("sim-1")])),
        );
        let Overlay::Picker(p) = &app.overlay else {
            panic!()
        };
        assert_eq!(p.selected, 1, "the current plant is preselected");
        update(&mut app, code(KeyCode::Down));
        assert!(update(&mut app, code(KeyCode::Enter)).is_empty());
        assert_eq!(
            app.overlay,
            Overlay::Confirm(Pending::Switch("other".into()))
        );
        assert_eq!(
            update(&mut app, key_msg('y')),
            vec![
                Effect::AllStop("plant switch"),
                Effect::Connect("other".into())
            ]
        );
        assert_eq!(app.conn, Conn::Connecting("other".into()));
        // A digit picks a row directly; the current plant is not switched to again.
        update(&mut app, key_msg('p'));
        update(
            &mut app,
            Msg::PlantList(Ok(vec![entry("other"), entry("sim-1")])),
        );
        update(&mut app, key_msg('2'));
        assert_eq!(
            app.overlay,
            Overlay::Confirm(Pending::Switch("sim-1".into()))
        );
        update(&mut app, key_msg('n'));
        update(&mut app, key_msg('p'));
        let failed = IpcError::Iceoryx {
            what: "listing".into(),
            detail: "failed".into(),
        };
        update(&mut app, Msg::PlantList(Err(failed.into())));
        update(&mut app, code(KeyCode::Enter));
        assert!(matches!(app.overlay, Overlay::Picker(_)));
        assert_eq!(update(&mut app, key_msg('r')), vec![Effect::ListPlants]);
        update(&mut app, code(KeyCode::Esc));
        assert_eq!(app.overlay, Overlay::None);
    }

    fn foreign(name: &str, user: &str, holder: bool) -> PlantEntry {
        let mut e = entry(name);
        e.about = Some(PlantAbout {
            user: user.into(),
            host: "rig-pc".into(),
            pid: 4242,
            started_unix_s: 1_765_807_320,
            profile: "rig alctr-2017, bearing soft".into(),
            holder: holder.then(|| alc_plant::ipc::LeaseHolder {
                who: "bob@desk".into(),
                pid: 77,
                silent: false,
            }),
        });
        e.controlled = holder;
        e
    }

    #[test]
    fn a_plant_is_described_by_who_started_it_and_who_holds_its_lease() {
        let (a, b) = describe(&foreign("rig-b", "alice", true));
        assert!(
            a.contains("rig-b") && a.contains("leased alice@rig-pc pid 4242"),
            "{a}"
        );
        assert_eq!(
            b,
            "since 2025-12-15 14:02 UTC · rig alctr-2017, bearing soft · lease bob@desk pid 77"
        );
        let (_, b) = describe(&foreign("rig-b", "alice", false));
        assert!(b.ends_with("lease free"), "{b}");
        let (a, b) = describe(&entry("old"));
        assert!(
            a.contains("pid 1") && b.contains("no about record"),
            "{a} {b}"
        );
        assert_eq!(utc(0), "1970-01-01 00:00 UTC");
        assert_eq!(utc(951_782_400 + 3_661), "2000-02-29 01:01 UTC");
    }

    #[test]
    fn a_switch_to_another_users_plant_warns_in_the_confirmation() {
        let mut app = live();
        app.user = "carol".into();
        update(&mut app, key_msg('p'));
        update(
            &mut app,
            Msg::PlantList(Ok(vec![foreign("rig-b", "alice", true), entry("sim-1")])),
        );
        update(&mut app, key_msg('1'));
        assert_eq!(
            app.overlay,
            Overlay::Confirm(Pending::Switch("rig-b".into()))
        );
        let w = app.switch_warning.clone().unwrap();
        assert!(
            w.contains("started by another user: alice@rig-pc (pid 4242)"),
            "{w}"
        );
        assert!(w.contains("lease is held by bob@desk pid 77"), "{w}");
        let mut p = Picker::new();
        p.listed(Ok(vec![foreign("mine", "carol", false)]), None);
        assert_eq!(p.warning("mine", "carol"), None);
        assert_eq!(p.warning("absent", "carol"), None);
    }

    #[test]
    fn the_keys_move_wrap_and_pick_within_the_list() {
        let mut p = Picker::new();
        assert_eq!(p.key(KeyEvent::from(KeyCode::Enter)), PickerInput::Stay);
        p.listed(Ok(vec![entry("a"), entry("b"), entry("c")]), Some("c"));
        assert_eq!(p.selected, 2);
        assert_eq!(p.key(KeyEvent::from(KeyCode::Char('j'))), PickerInput::Stay);
        assert_eq!(p.selected, 0, "down wraps to the top");
        assert_eq!(p.key(KeyEvent::from(KeyCode::Up)), PickerInput::Stay);
        assert_eq!(p.selected, 2, "up wraps to the bottom");
        assert_eq!(p.key(KeyEvent::from(KeyCode::Char('4'))), PickerInput::Stay);
        assert_eq!(
            p.key(KeyEvent::from(KeyCode::Char('2'))),
            PickerInput::Choose("b".into())
        );
        assert_eq!(
            p.key(KeyEvent::from(KeyCode::Char('r'))),
            PickerInput::Refresh
        );
        assert_eq!(p.entries, None);
        assert_eq!(
            p.key(KeyEvent::from(KeyCode::Char('q'))),
            PickerInput::Close
        );
    }
}
