//! The test-point form: its state ([`Form`]), what its keys do ([`Form::key`]) and the parsing
//! of what was typed into a [`TestPoint`] ([`Form::test_point`]), checked against the plant.
//!
//! Pure: the form knows nothing of the rest of the console; `app` opens it, applies the point
//! it gives and logs. Its keys are its own (typing, Tab, Enter, Esc) and are shown in its hint
//! line, [`HINT`]; only the all-stop of the keymap reaches past it.

use alc_plant::PlantInfo;
use crossterm::event::{KeyCode, KeyEvent};

use alc_engine::measure::{MeasureError, SyncWindow};
use alc_engine::sequence::TestPoint;

/// The form's keys, as its last line shows them.
pub const HINT: &str = "Tab next · Enter apply · Esc cancel";

/// Longest text a field takes, in characters.
const FIELD_LEN: usize = 12;

/// The bearing of a simulated rig the console started (the form's last field).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bearing {
    Soft,
    Stiff,
}

impl Bearing {
    pub fn name(self) -> &'static str {
        match self {
            Bearing::Soft => "soft",
            Bearing::Stiff => "stiff",
        }
    }

    fn other(self) -> Self {
        match self {
            Bearing::Soft => Bearing::Stiff,
            Bearing::Stiff => Bearing::Soft,
        }
    }
}

/// A field of the test point form.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Field {
    Freq,
    Force,
    Static,
    Bearing,
}

/// Why the form's values are not a test point.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FormError {
    #[error("{what} '{text}' is not a number")]
    NotANumber { what: &'static str, text: String },
    /// No window of whole periods at this frequency and the plant's sample rate.
    #[error(transparent)]
    Frequency(#[from] MeasureError),
    /// Outside the plant's limits.
    #[error(transparent)]
    Limits(#[from] alc_plant::LimitError),
    #[error("{what} '{value_n} N' must not be negative")]
    Negative { what: &'static str, value_n: f64 },
    /// A key that is no part of a number, typed into a number field (it is not taken).
    #[error("'{key}' is not taken: the {what} is a number (digits, '.', '-', 'e')")]
    NotANumberKey { what: &'static str, key: char },
    /// The field is full (it is not taken).
    #[error("the {what} holds at most {FIELD_LEN} characters")]
    FieldFull { what: &'static str },
}

/// What a key did to the form.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FormInput {
    /// The form stays open (a field was edited or focused, or the key means nothing here).
    Stay,
    /// Esc: close, the test point unchanged.
    Cancel,
    /// Enter: apply the values, if they are a test point.
    Submit,
}

/// The test point form.
#[derive(Debug, Clone, PartialEq)]
pub struct Form {
    pub freq: String,
    pub force: String,
    pub static_n: String,
    /// Only for a simulation the console started.
    pub bearing: Option<Bearing>,
    pub focus: Field,
    /// The next typed character replaces the field (it was just focused).
    pub fresh: bool,
    pub error: Option<FormError>,
}

impl Form {
    /// The form filled with `point`, the frequency field focused.
    pub fn new(point: &TestPoint, bearing: Option<Bearing>) -> Self {
        Form {
            freq: fmt_num(point.freq_rad_s),
            force: fmt_num(point.excitation_n),
            static_n: fmt_num(point.static_n),
            bearing,
            focus: Field::Freq,
            fresh: true,
            error: None,
        }
    }

    fn fields(&self) -> Vec<Field> {
        let mut f = vec![Field::Freq, Field::Force, Field::Static];
        if self.bearing.is_some() {
            f.push(Field::Bearing);
        }
        f
    }

    /// The focused field as a message names it.
    fn focus_name(&self) -> &'static str {
        match self.focus {
            Field::Freq => "frequency",
            Field::Force => "force",
            Field::Static => "static load",
            Field::Bearing => "bearing",
        }
    }

    fn text_mut(&mut self) -> Option<&mut String> {
        match self.focus {
            Field::Freq => Some(&mut self.freq),
            Field::Force => Some(&mut self.force),
            Field::Static => Some(&mut self.static_n),
            Field::Bearing => None,
        }
    }

    fn step_focus(&mut self, by: isize) {
        let fields = self.fields();
        let i = fields.iter().position(|f| *f == self.focus).unwrap_or(0) as isize;
        let n = fields.len() as isize;
        self.focus = fields[((i + by).rem_euclid(n)) as usize];
        self.fresh = true;
    }

    /// One key: Tab/↓ and Shift-Tab/↑ move the focus, digits, `.`, `-` and `e` type (the
    /// first one replaces a just-focused field), Backspace deletes, ←/→/Space switch the
    /// bearing, Enter submits and Esc cancels.
    pub fn key(&mut self, k: KeyEvent) -> FormInput {
        match k.code {
            KeyCode::Esc => return FormInput::Cancel,
            KeyCode::Enter => return FormInput::Submit,
            KeyCode::Tab | KeyCode::Down => self.step_focus(1),
            KeyCode::BackTab | KeyCode::Up => self.step_focus(-1),
            KeyCode::Backspace => {
                self.fresh = false;
                if let Some(t) = self.text_mut() {
                    t.pop();
                }
            }
            KeyCode::Left | KeyCode::Right | KeyCode::Char(' ') if self.focus == Field::Bearing => {
                self.bearing = self.bearing.map(Bearing::other);
            }
            KeyCode::Char(c) if c.is_ascii_digit() || c == '.' || c == '-' || c == 'e' => {
                let fresh = std::mem::replace(&mut self.fresh, false);
                let what = self.focus_name();
                let mut full = false;
                if let Some(t) = self.text_mut() {
                    if fresh {
                        t.clear();
                    }
                    if t.len() < FIELD_LEN {
                        t.push(c);
                    } else {
                        full = true;
                    }
                }
                self.error = full.then_some(FormError::FieldFull { what });
            }
            // Refused with a message, never dropped silently.
            KeyCode::Char(key) if self.focus != Field::Bearing => {
                self.error = Some(FormError::NotANumberKey {
                    what: self.focus_name(),
                    key,
                });
            }
            _ => {}
        }
        FormInput::Stay
    }

    /// The test point the fields give, checked against the plant (its sample rate and its
    /// shaker limit; without a plant, 10 kHz and no limit). The excitation phase is not on
    /// the form: `excitation_phase_deg` is kept.
    pub fn test_point(
        &self,
        info: Option<&PlantInfo>,
        excitation_phase_deg: f64,
    ) -> Result<TestPoint, FormError> {
        let num = |text: &str, what: &'static str| -> Result<f64, FormError> {
            text.trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| FormError::NotANumber {
                    what,
                    text: text.to_string(),
                })
        };
        let freq = num(&self.freq, "frequency")?;
        let force = num(&self.force, "force")?;
        let st = num(&self.static_n, "static load")?;
        // The plant's limits, the same check the sequence and the plant make; with no plant
        // yet, only what holds for any plant.
        match info {
            Some(i) => {
                i.limits.check_test_point(freq, force, st)?;
                SyncWindow::default().length(freq, i.sample_rate_hz)?;
            }
            None => {
                for (what, value_n) in [("force", force), ("static load", st)] {
                    if value_n < 0.0 {
                        return Err(FormError::Negative { what, value_n });
                    }
                }
            }
        }
        Ok(TestPoint {
            freq_rad_s: freq,
            excitation_n: force,
            excitation_phase_deg,
            static_n: st,
        })
    }
}

/// A number as the form shows it: whole numbers without a fraction.
fn fmt_num(x: f64) -> String {
    if x.fract() == 0.0 {
        format!("{x:.0}")
    } else {
        format!("{x}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::console::app::{Effect, Overlay, default_point, update};
    use crate::console::fixtures::{code, info, key_msg, live, running};
    use alc_engine::sequence::{Action, Stage};
    use crossterm::event::KeyModifiers;

    fn press(f: &mut Form, keys: &str) {
        for c in keys.chars() {
            f.key(KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE));
        }
    }

    #[test]
    fn typing_replaces_a_fresh_field_and_the_values_parse_against_the_plant() {
        let mut f = Form::new(&default_point(), None);
        assert_eq!((f.freq.as_str(), f.force.as_str()), ("650", "350"));
        press(&mut f, "440");
        assert_eq!(f.freq, "440", "the first digit replaces the focused field");
        f.key(KeyEvent::new(KeyCode::Tab, KeyModifiers::NONE));
        f.key(KeyEvent::new(KeyCode::Backspace, KeyModifiers::NONE));
        press(&mut f, "7");
        assert_eq!(
            f.force, "357",
            "Backspace edits the field it does not replace"
        );
        let p = f.test_point(Some(&info()), 12.5).unwrap();
        assert_eq!(
            (p.freq_rad_s, p.excitation_n, p.static_n),
            (440.0, 357.0, 175.0)
        );
        assert_eq!(p.excitation_phase_deg, 12.5);
        // Without a bearing the focus cycles over three fields.
        for _ in 0..2 {
            f.key(KeyEvent::new(KeyCode::Tab, KeyModifiers::NONE));
        }
        assert_eq!(f.focus, Field::Freq);
        assert_eq!(
            f.key(KeyEvent::new(KeyCode::Esc, KeyModifiers::NONE)),
            FormInput::Cancel
        );
    }

    #[test]
    fn the_errors_name_the_field_and_the_bad_value() {
        let mut f = Form::new(&default_point(), None);
        f.force = "abc".into();
        assert_eq!(
            f.test_point(Some(&info()), 0.0).unwrap_err().to_string(),
            "force 'abc' is not a number"
        );
        f.force = "1200".into();
        assert_eq!(
            f.test_point(Some(&info()), 0.0).unwrap_err().to_string(),
            "excitation '1200 N' + static '175 N' exceeds the shaker limit '1000 N'"
        );
        f.force = "900".into();
        assert!(matches!(
            f.test_point(Some(&info()), 0.0),
            Err(FormError::Limits(_))
        ));
        f.force = "800".into();
        // Without a plant there is no shaker limit.
        assert!(f.test_point(None, 0.0).is_ok());
        f.static_n = "-1".into();
        assert!(matches!(
            f.test_point(None, 0.0),
            Err(FormError::Negative {
                what: "static load",
                ..
            })
        ));
        f.static_n = "175".into();
        // The plant's frequency range, in the seam's words.
        f.freq = "40000".into();
        let e = f.test_point(Some(&info()), 0.0).unwrap_err();
        assert!(matches!(e, FormError::Limits(_)), "{e:?}");
        assert!(e.to_string().contains("10 to 15708 rad/s"), "{e}");
    }

    /// Every refusal of issue 12 item 5 names the plant's limit, rounded, with units; NaN and
    /// infinity are refused in every field.
    #[test]
    fn each_refusal_names_the_plants_limit_with_units() {
        let cases: [(&str, &str, &str, &str); 5] = [
            (
                "5e-324",
                "350",
                "175",
                "test frequency '5e-324 rad/s' is outside the plant's range 10 to 15708 rad/s",
            ),
            (
                "5",
                "350",
                "175",
                "test frequency '5 rad/s' is outside the plant's range 10 to 15708 rad/s",
            ),
            (
                "650",
                "900",
                "175",
                "excitation '900 N' + static '175 N' exceeds the shaker limit '1000 N'",
            ),
            (
                "650",
                "350",
                "-1",
                "static preload '-1 N' is outside the plant's range 0 to 1000 N",
            ),
            (
                "650",
                "350",
                "1200",
                "static preload '1200 N' is outside the plant's range 0 to 1000 N",
            ),
        ];
        for (freq, force, st, want) in cases {
            let mut f = Form::new(&default_point(), None);
            (f.freq, f.force, f.static_n) = (freq.into(), force.into(), st.into());
            let e = f.test_point(Some(&info()), 0.0).unwrap_err();
            assert_eq!(e.to_string(), want);
        }
        for bad in ["NaN", "inf", "-inf"] {
            for field in 0..3 {
                let mut f = Form::new(&default_point(), None);
                let (what, slot) = match field {
                    0 => ("frequency", &mut f.freq),
                    1 => ("force", &mut f.force),
                    _ => ("static load", &mut f.static_n),
                };
                *slot = bad.into();
                let e = f.test_point(Some(&info()), 0.0).unwrap_err();
                assert_eq!(e.to_string(), format!("{what} '{bad}' is not a number"));
            }
        }
    }

    #[test]
    fn the_form_sets_the_test_point() {
        let mut app = live();
        update(&mut app, key_msg('t'));
        for c in "440".chars() {
            update(&mut app, key_msg(c));
        }
        update(&mut app, code(KeyCode::Tab));
        for c in "50".chars() {
            update(&mut app, key_msg(c));
        }
        update(&mut app, code(KeyCode::Tab));
        update(&mut app, code(KeyCode::Backspace));
        update(&mut app, key_msg('0'));
        let fx = update(&mut app, code(KeyCode::Enter));
        let p = TestPoint {
            freq_rad_s: 440.0,
            excitation_n: 50.0,
            excitation_phase_deg: 0.0,
            static_n: 170.0,
        };
        assert_eq!(fx, vec![Effect::Engine(Action::SetTestPoint(p))]);
        assert_eq!(app.overlay, Overlay::None);
        assert_eq!(app.point, p);
    }

    #[test]
    fn the_form_refuses_bad_values_and_esc_cancels() {
        let mut app = live();
        update(&mut app, key_msg('t'));
        update(&mut app, key_msg('-'));
        update(&mut app, key_msg('5'));
        assert!(update(&mut app, code(KeyCode::Enter)).is_empty());
        let Overlay::Form(f) = &app.overlay else {
            panic!("form closed")
        };
        let e = f.error.as_ref().unwrap().to_string();
        assert!(e.contains("frequency"), "{e}");
        update(&mut app, code(KeyCode::Tab));
        update(&mut app, key_msg('5'));
        update(&mut app, key_msg('0'));
        update(&mut app, key_msg('0'));
        update(&mut app, key_msg('0'));
        update(&mut app, code(KeyCode::BackTab));
        update(&mut app, key_msg('6'));
        update(&mut app, key_msg('0'));
        assert!(update(&mut app, code(KeyCode::Enter)).is_empty());
        let Overlay::Form(f) = &app.overlay else {
            panic!("form closed")
        };
        let e = f.error.as_ref().unwrap().to_string();
        assert!(e.contains("excitation '5000 N'"), "{e}");
        update(&mut app, code(KeyCode::Esc));
        assert_eq!(app.overlay, Overlay::None);
        assert_eq!(app.point, default_point());
        // Not during a run.
        running(&mut app, Stage::Settle, false);
        update(&mut app, key_msg('t'));
        assert_eq!(app.overlay, Overlay::None);
    }

    #[test]
    fn changing_the_bearing_restarts_the_console_sim() {
        let mut app = live();
        update(&mut app, key_msg('t'));
        for _ in 0..3 {
            update(&mut app, code(KeyCode::Tab));
        }
        update(&mut app, key_msg(' '));
        let fx = update(&mut app, code(KeyCode::Enter));
        assert_eq!(fx[1], Effect::RestartSim(Bearing::Stiff));
        // A plant the console did not start has no bearing field.
        app.sim_bearing = None;
        update(&mut app, key_msg('t'));
        let Overlay::Form(f) = &app.overlay else {
            panic!()
        };
        assert_eq!(f.bearing, None);
    }

    #[test]
    fn a_letter_in_a_number_field_is_refused_with_a_message() {
        let mut f = Form::new(&crate::console::app::default_point(), None);
        let before = f.freq.clone();
        assert_eq!(f.key(KeyEvent::from(KeyCode::Char('k'))), FormInput::Stay);
        assert_eq!(f.freq, before);
        let e = f.error.clone().unwrap().to_string();
        assert_eq!(
            e,
            "'k' is not taken: the frequency is a number (digits, '.', '-', 'e')"
        );
        f.key(KeyEvent::from(KeyCode::Char('7')));
        assert_eq!(f.error, None, "a digit clears it");
        for _ in 0..FIELD_LEN {
            f.key(KeyEvent::from(KeyCode::Char('1')));
        }
        assert!(f.error.clone().unwrap().to_string().contains("at most 12"));
    }
}
