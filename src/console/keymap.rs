//! The keymap: one table, [`KEYS`], of the operator's keys. Each [`KeyBinding`] says which
//! keys, the [`Command`] they give, where they are read ([`Context`]), the footer label, the
//! help text and when the footer shows them ([`When`]).
//!
//! The table drives all three uses, so a key is written once: `update` reads a key through
//! [`lookup`], the help screen lists [`KEYS`] ([`help_rows`]) and the footer shows the bindings
//! that apply in the current state ([`footer`]). The dialogs (confirm, test-point form, plant
//! picker) read their own keys and show them in their own hint line; the all-stop binding
//! reaches into every one of them. Pure: the state the table looks at is a [`KeyState`].

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

use alc_engine::sequence::{Mode, Stage};

/// A key as the operator presses it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Key {
    /// This character, whatever the modifiers.
    Char(char),
    /// This letter in either case, whatever the modifiers (Caps Lock must not disarm it).
    Letter(char),
    /// Control and this letter.
    Ctrl(char),
    Esc,
    Enter,
    PageUp,
    PageDown,
}

impl Key {
    /// Whether the key event is this key.
    pub fn matches(self, k: &KeyEvent) -> bool {
        match self {
            Key::Char(c) => k.code == KeyCode::Char(c),
            Key::Letter(c) => {
                k.code == KeyCode::Char(c.to_ascii_lowercase())
                    || k.code == KeyCode::Char(c.to_ascii_uppercase())
            }
            Key::Ctrl(c) => {
                k.modifiers.contains(KeyModifiers::CONTROL) && k.code == KeyCode::Char(c)
            }
            Key::Esc => k.code == KeyCode::Esc,
            Key::Enter => k.code == KeyCode::Enter,
            Key::PageUp => k.code == KeyCode::PageUp,
            Key::PageDown => k.code == KeyCode::PageDown,
        }
    }

    /// The key as the screen names it: `x`, `Ctrl-C`, `Esc`.
    pub fn name(self) -> String {
        match self {
            Key::Char(c) | Key::Letter(c) => c.to_string(),
            Key::Ctrl(c) => format!("Ctrl-{}", c.to_ascii_uppercase()),
            Key::Esc => "Esc".into(),
            Key::Enter => "Enter".into(),
            Key::PageUp => "PgUp".into(),
            Key::PageDown => "PgDn".into(),
        }
    }
}

/// Where a key is read: the main screen or the overlay on top of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Context {
    Main,
    Help,
    Confirm,
    Form,
    Picker,
    /// A run's report screen.
    Report,
    /// The session history.
    History,
    /// The export prompt: letters are typed into its path, so only Ctrl-C all-stops there.
    Export,
}

/// Every context where `x` is not typed: for the all-stop.
const EVERYWHERE: &[Context] = &[
    Context::Main,
    Context::Help,
    Context::Confirm,
    Context::Form,
    Context::Picker,
    Context::Report,
    Context::History,
];

/// What a key asks for; `app` carries it out (or says why not).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    AllStop,
    Levitate,
    TestPoint,
    Start,
    Next,
    ToggleMode,
    Reidentify,
    Rearm,
    Plants,
    Help,
    CloseHelp,
    Quit,
    /// The last run's report screen.
    Report,
    /// The session history (opens and closes it).
    History,
    /// The export prompt (the session's report as Markdown and CSV).
    Export,
    /// Scroll the event log back (older messages).
    LogOlder,
    /// Scroll the event log forth (newer messages).
    LogNewer,
    /// Take the control lease over from a console that is gone (asks y).
    TakeLease,
}

/// When the footer shows a binding. The key is read in its contexts whatever the state: when
/// it does not apply, `update` logs why it is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum When {
    Always,
    /// No run is going on.
    Idle,
    /// The stage is measured and waits for `Next`.
    Holding,
    /// Adapting or at the report.
    Adapting,
    /// An abort level latched.
    Latched,
}

/// A binding's label in the footer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Label {
    /// Not in the footer (the key belongs to an overlay).
    Hidden,
    Text(&'static str),
    /// `land` while the housing levitates, `levitate first` while it is landed between runs,
    /// else `levitate`.
    Levitation,
    /// The mode the key switches to.
    OtherMode,
}

/// What the keymap looks at of the console's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeyState {
    pub stage: Stage,
    /// A run is going on (not idle, not finished).
    pub running: bool,
    pub holding: bool,
    pub latched: bool,
    pub levitating: bool,
    pub mode: Mode,
}

impl When {
    pub fn holds(self, s: &KeyState) -> bool {
        match self {
            When::Always => true,
            When::Idle => !s.running,
            When::Holding => s.holding,
            When::Adapting => matches!(s.stage, Stage::Adapt { .. } | Stage::Report),
            When::Latched => s.latched,
        }
    }
}

impl Label {
    /// The text in state `s`; `None` when hidden.
    pub fn text(self, s: &KeyState) -> Option<&'static str> {
        match self {
            Label::Hidden => None,
            Label::Text(t) => Some(t),
            // Landed between runs, levitating is the next step (a start lifts off first too).
            Label::Levitation => Some(match (s.levitating, s.running) {
                (true, _) => "land",
                (false, false) => "levitate first",
                (false, true) => "levitate",
            }),
            Label::OtherMode => Some(match s.mode {
                Mode::Manual => "auto",
                Mode::Auto => "manual",
            }),
        }
    }
}

/// One row of the keymap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeyBinding {
    pub keys: &'static [Key],
    pub command: Command,
    /// Where the keys are read.
    pub contexts: &'static [Context],
    pub footer: Label,
    pub help: &'static str,
    /// When the footer shows it.
    pub when: When,
}

impl KeyBinding {
    /// The keys as the help screen lists them: `x, Ctrl-C`.
    pub fn key_names(&self) -> String {
        self.keys
            .iter()
            .map(|k| k.name())
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Whether the footer shows this binding in state `s`.
    pub fn in_footer(&self, s: &KeyState) -> bool {
        self.contexts.contains(&Context::Main)
            && self.footer.text(s).is_some()
            && self.when.holds(s)
    }
}

/// Every operator key, in the footer's and the help screen's order. All-stop comes first: it
/// is read before anything else, in every screen and dialog, and is never confirmed.
pub const KEYS: &[KeyBinding] = &[
    KeyBinding {
        keys: &[Key::Letter('x'), Key::Ctrl('c')],
        command: Command::AllStop,
        contexts: EVERYWHERE,
        footer: Label::Text("STOP"),
        help: "ALL-STOP: shakers to zero, run ended (never asks)",
        when: When::Always,
    },
    KeyBinding {
        keys: &[Key::Char('l')],
        command: Command::Levitate,
        contexts: &[Context::Main],
        footer: Label::Levitation,
        help: "levitate / land",
        when: When::Always,
    },
    KeyBinding {
        keys: &[Key::Char('t')],
        command: Command::TestPoint,
        contexts: &[Context::Main],
        footer: Label::Text("point"),
        help: "test point: frequency, force, static load, bearing",
        when: When::Idle,
    },
    KeyBinding {
        keys: &[Key::Char('s')],
        command: Command::Start,
        contexts: &[Context::Main],
        footer: Label::Text("start"),
        help: "start the run (asks y)",
        when: When::Idle,
    },
    KeyBinding {
        keys: &[Key::Char('n')],
        command: Command::Next,
        contexts: &[Context::Main],
        footer: Label::Text("next"),
        help: "next stage (manual mode)",
        when: When::Holding,
    },
    KeyBinding {
        keys: &[Key::Char('m')],
        command: Command::ToggleMode,
        contexts: &[Context::Main],
        footer: Label::OtherMode,
        help: "auto / manual stepping",
        when: When::Always,
    },
    KeyBinding {
        keys: &[Key::Char('i')],
        command: Command::Reidentify,
        contexts: &[Context::Main],
        footer: Label::Text("re-id"),
        help: "re-identify the influence T̂",
        when: When::Adapting,
    },
    KeyBinding {
        keys: &[Key::Char('a')],
        command: Command::Rearm,
        contexts: &[Context::Main],
        footer: Label::Text("re-arm"),
        help: "re-arm after a latched abort",
        when: When::Latched,
    },
    KeyBinding {
        keys: &[Key::Char('p')],
        command: Command::Plants,
        contexts: &[Context::Main],
        footer: Label::Text("plant"),
        help: "plant picker (all-stops the old plant)",
        when: When::Always,
    },
    KeyBinding {
        keys: &[Key::Char('?')],
        command: Command::Help,
        contexts: &[Context::Main, Context::Help],
        footer: Label::Text("help"),
        help: "open / close this help",
        when: When::Always,
    },
    KeyBinding {
        keys: &[Key::Char('q')],
        command: Command::Quit,
        contexts: &[Context::Main],
        footer: Label::Text("quit"),
        help: "all-stop and quit",
        when: When::Always,
    },
    KeyBinding {
        keys: &[Key::PageUp],
        command: Command::LogOlder,
        contexts: &[Context::Main],
        footer: Label::Hidden,
        help: "event log: older messages (each shown in full)",
        when: When::Always,
    },
    KeyBinding {
        keys: &[Key::PageDown],
        command: Command::LogNewer,
        contexts: &[Context::Main],
        footer: Label::Hidden,
        help: "event log: newer messages",
        when: When::Always,
    },
    KeyBinding {
        keys: &[Key::Char('T')],
        command: Command::TakeLease,
        contexts: &[Context::Main],
        footer: Label::Hidden,
        help: "take the lease over from a console that is gone (asks y)",
        when: When::Always,
    },
    KeyBinding {
        keys: &[Key::Esc, Key::Char('q'), Key::Enter],
        command: Command::CloseHelp,
        contexts: &[Context::Help, Context::Report],
        footer: Label::Hidden,
        help: "close this help or the report",
        when: When::Always,
    },
    KeyBinding {
        keys: &[Key::Char('r')],
        command: Command::Report,
        contexts: &[Context::Main, Context::History],
        footer: Label::Hidden,
        help: "the last run's report: force, k, c, intervals",
        when: When::Always,
    },
    KeyBinding {
        keys: &[Key::Char('h')],
        command: Command::History,
        contexts: &[Context::Main, Context::Report, Context::History],
        footer: Label::Hidden,
        help: "session history (↑↓ PgUp PgDn, Enter, Esc)",
        when: When::Always,
    },
    KeyBinding {
        keys: &[Key::Char('e')],
        command: Command::Export,
        contexts: &[Context::Main, Context::Report, Context::History],
        footer: Label::Hidden,
        help: "export the session report (Markdown + CSV)",
        when: When::Always,
    },
    KeyBinding {
        keys: &[Key::Ctrl('c')],
        command: Command::AllStop,
        contexts: &[Context::Export],
        footer: Label::Hidden,
        help: "ALL-STOP in the export prompt (x is typed)",
        when: When::Always,
    },
];

/// The command a key gives in `ctx`, if any (the first binding wins).
pub fn lookup(ctx: Context, k: &KeyEvent) -> Option<Command> {
    KEYS.iter()
        .find(|b| b.contexts.contains(&ctx) && b.keys.iter().any(|key| key.matches(k)))
        .map(|b| b.command)
}

/// One key of the footer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FooterKey {
    /// The first key of the binding.
    pub key: String,
    pub label: &'static str,
    pub command: Command,
}

/// The footer of the main screen: the bindings that apply in state `s`, in table order.
pub fn footer(s: &KeyState) -> Vec<FooterKey> {
    KEYS.iter()
        .filter(|b| b.in_footer(s))
        .filter_map(|b| {
            Some(FooterKey {
                key: b.keys.first()?.name(),
                label: b.footer.text(s)?,
                command: b.command,
            })
        })
        .collect()
}

/// The help screen: every binding's keys and help text, in table order.
pub fn help_rows() -> Vec<(String, &'static str)> {
    KEYS.iter().map(|b| (b.key_names(), b.help)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::console::app::{App, Msg, Overlay, update};
    use crate::console::fixtures::{key_msg, live, running, summary};
    use crate::console::view::{Theme, view};
    use ratatui::Terminal;
    use ratatui::backend::TestBackend;

    const CONTEXTS: [Context; 7] = [
        Context::Main,
        Context::Help,
        Context::Confirm,
        Context::Form,
        Context::Picker,
        Context::Report,
        Context::History,
    ];

    fn screen(app: &App) -> Vec<String> {
        let mut term = Terminal::new(TestBackend::new(80, 24)).unwrap();
        term.draw(|f| view(f, app, &Theme::color())).unwrap();
        let buf = term.backend().buffer().clone();
        (0..buf.area.height)
            .map(|y| (0..buf.area.width).map(|x| buf[(x, y)].symbol()).collect())
            .collect()
    }

    /// The footer's keys, read off the screen's last line: `x STOP  l land …` → [x, l, …].
    fn footer_keys(app: &App) -> Vec<String> {
        // Entries are separated by two spaces; a label may have more than one word.
        let last = screen(app).pop().unwrap();
        last.split("  ")
            .filter_map(|e| e.split_whitespace().next())
            .map(str::to_string)
            .collect()
    }

    #[test]
    fn every_key_in_the_table_is_on_the_help_screen() {
        let mut app = live();
        update(&mut app, key_msg('?'));
        assert_eq!(app.overlay, Overlay::Help);
        let help = screen(&app).join("\n");
        for b in KEYS {
            // The row: the binding's keys, two spaces, its text.
            let want = format!("{}  {}", b.key_names(), b.help);
            let row = help
                .lines()
                .find(|l| l.contains(&want))
                .unwrap_or_else(|| panic!("no {want:?} on the help screen:\n{help}"));
            for k in b.keys {
                assert!(
                    row.contains(&k.name()),
                    "{} is not on the help row of {:?}:\n{help}",
                    k.name(),
                    b.command
                );
            }
        }
    }

    #[test]
    fn the_footer_shows_exactly_the_keys_that_apply_now() {
        let mut states = vec![("idle", live())];
        for (name, stage, holding) in [
            ("settle", Stage::Settle, false),
            ("holding", Stage::Uncontrolled, true),
            ("adapting", Stage::Adapt { iteration: 1 }, false),
            ("report", Stage::Report, false),
        ] {
            let mut app = live();
            running(&mut app, stage, holding);
            states.push((name, app));
        }
        let mut latched = live();
        running(&mut latched, Stage::Identify { step: 1, of: 2 }, false);
        let mut s = summary(40, true);
        s.coil_peak_a[3] = 7.9;
        update(&mut latched, Msg::Block(Box::new(s)));
        states.push(("latched", latched));
        let mut landed = live();
        update(&mut landed, Msg::Block(Box::new(summary(31, false))));
        update(&mut landed, key_msg('m'));
        states.push(("landed, auto", landed));

        for (name, app) in &states {
            let ks = app.key_state();
            let want: Vec<String> = KEYS
                .iter()
                .filter(|b| b.in_footer(&ks))
                .map(|b| b.keys[0].name())
                .collect();
            assert_eq!(footer_keys(app), want, "{name}");
            // Each shown key is bound in the main screen and its condition holds.
            for k in footer(&ks) {
                let b = KEYS.iter().find(|b| b.command == k.command).unwrap();
                assert!(b.when.holds(&ks) && b.contexts.contains(&Context::Main));
            }
        }
        let shown = |i: usize| footer_keys(&states[i].1).join(" ");
        assert_eq!(shown(0), "x l t s m p ? q", "idle");
        assert_eq!(shown(1), "x l m p ? q", "settle: no start, no point");
        assert_eq!(shown(2), "x l n m p ? q", "holding");
        assert_eq!(shown(3), "x l m i p ? q", "adapting");
        assert_eq!(shown(4), "x l t s m i p ? q", "report");
        assert!(shown(5).contains(" a "), "latched: {}", shown(5));
        let last = screen(&states[6].1).pop().unwrap();
        assert!(
            last.contains("l levitate first") && last.contains("m manual"),
            "{last}"
        );
    }

    #[test]
    fn no_key_means_two_things_in_one_context() {
        let probe = [
            KeyEvent::new(KeyCode::Char('x'), KeyModifiers::NONE),
            KeyEvent::new(KeyCode::Char('X'), KeyModifiers::SHIFT),
            KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL),
            KeyEvent::new(KeyCode::Esc, KeyModifiers::NONE),
            KeyEvent::new(KeyCode::Enter, KeyModifiers::NONE),
        ];
        for ctx in CONTEXTS {
            let mut seen: Vec<(Key, Command)> = Vec::new();
            for b in KEYS.iter().filter(|b| b.contexts.contains(&ctx)) {
                for &k in b.keys {
                    assert!(
                        !seen.iter().any(|(s, _)| *s == k),
                        "{} bound twice in {ctx:?}",
                        k.name()
                    );
                    seen.push((k, b.command));
                    // The table's lookup finds this binding for this key.
                    let ev = match k {
                        Key::Char(c) | Key::Letter(c) => {
                            KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE)
                        }
                        Key::Ctrl(c) => KeyEvent::new(KeyCode::Char(c), KeyModifiers::CONTROL),
                        Key::Esc => KeyEvent::new(KeyCode::Esc, KeyModifiers::NONE),
                        Key::Enter => KeyEvent::new(KeyCode::Enter, KeyModifiers::NONE),
                        Key::PageUp => KeyEvent::new(KeyCode::PageUp, KeyModifiers::NONE),
                        Key::PageDown => KeyEvent::new(KeyCode::PageDown, KeyModifiers::NONE),
                    };
                    assert_eq!(lookup(ctx, &ev), Some(b.command), "{} in {ctx:?}", k.name());
                }
            }
        }
        // The all-stop is read everywhere, in either case; plain `c` is not it.
        for ctx in CONTEXTS {
            for k in &probe[..3] {
                assert_eq!(lookup(ctx, k), Some(Command::AllStop), "{k:?} in {ctx:?}");
            }
        }
        let c = KeyEvent::new(KeyCode::Char('c'), KeyModifiers::NONE);
        assert_eq!(lookup(Context::Main, &c), None);
        // In help, q closes the help and does not quit.
        let q = KeyEvent::new(KeyCode::Char('q'), KeyModifiers::NONE);
        assert_eq!(lookup(Context::Help, &q), Some(Command::CloseHelp));
        assert_eq!(lookup(Context::Main, &q), Some(Command::Quit));
        assert_eq!(lookup(Context::Form, &q), None);
        assert_eq!(lookup(Context::Main, &probe[3]), None);
        // The export prompt takes letters as text: only Ctrl-C all-stops there.
        assert_eq!(lookup(Context::Export, &probe[0]), None);
        assert_eq!(lookup(Context::Export, &probe[2]), Some(Command::AllStop));
        for c in ['h', 'e', 'q', 'r'] {
            let k = KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE);
            assert_eq!(lookup(Context::Export, &k), None, "{c}");
        }
    }
}
