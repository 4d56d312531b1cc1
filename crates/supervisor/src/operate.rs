//! The operator's changes to a running cell (`deltacell set`, `switch`, `hold`,
//! `resume`), as the supervisor takes them: validated first (the same typed
//! overlay as `--set`, the keys a running cell may change, a model-based ILC's
//! gains against the theorem), then at an iteration boundary: the run is cut
//! after the iteration in progress (the plant names it), and the next run
//! carries the cell on with the change ([`Segment`]). A refusal changes
//! nothing and is one line.

use deltacell_config::{Scenario, Setting, live_key};
use deltacell_msgs::{ChangeKind, Parameters, Role, RoleState};
use deltacell_operate::{Endpoint, Pending, Request};
use deltacell_runtime::monotonic_ns;

use crate::Progress;
use crate::error::SuperviseError;
use crate::link::{ControlLink, Segment};

/// A change taken, waiting for the plant to name the boundary.
struct Waiting {
    pending: Pending,
    kind: ChangeKind,
    /// The run after the boundary, its `first` still to be set.
    next: Segment,
    /// A `set`'s: the settings after it and the scenario they make.
    revised: Option<(Vec<Setting>, Scenario)>,
    /// A `set` past the theorem's check.
    unchecked: bool,
}

/// The supervisor's side of the control path.
pub(crate) struct Operator {
    endpoint: Endpoint,
    /// The session's scenario, before any operator's setting.
    base: Scenario,
    /// The scenario of the revision in force (the session's, with the settings).
    scenario: Scenario,
    /// The operator's settings in force, a key once each.
    settings: Vec<Setting>,
    revision: u32,
    seq: u64,
    waiting: Option<Waiting>,
}

impl Operator {
    /// Opens the cell's control endpoint (`deltacell_operate`).
    pub(crate) fn open(scenario: &Scenario) -> Result<Self, SuperviseError> {
        Ok(Self {
            endpoint: Endpoint::bind(&scenario.cell())?,
            base: scenario.clone(),
            scenario: scenario.clone(),
            settings: Vec::new(),
            revision: 0,
            seq: 0,
            waiting: None,
        })
    }

    /// The revision in force, for the next planned controller's run.
    pub(crate) fn revision(&self) -> u32 {
        self.revision
    }

    /// One look: a request taken (answered at once if it is refused or needs
    /// no boundary), a boundary named by the plant. `Some` with the run that
    /// follows this one's cut (the caller sent nothing yet for it: this has
    /// sent the cut and the parameters).
    pub(crate) fn look(
        &mut self,
        run: u32,
        seg: &mut Segment,
        last: u32,
        link: &mut ControlLink,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Option<Segment>, SuperviseError> {
        if self.waiting.is_some() {
            return self.boundary(run, seg, last, link, progress);
        }
        let Some(pending) = self.endpoint.poll() else {
            return Ok(None);
        };
        let Some(waiting) = self.judge(pending, seg) else {
            return Ok(None);
        };
        let (kind, next) = (waiting.kind, waiting.next);
        if kind == ChangeKind::Resume {
            link.cut(run, 0)?;
            let line = format!("resumed: iteration {} follows", seg.first);
            self.record(link, kind, &next, "resume", false, progress, &line)?;
            waiting.pending.answer(true, &line);
            return Ok(Some(next));
        }
        if seg.hold {
            // Held: no iteration runs; the change waits for the resume, which
            // goes on at the iteration the hold kept.
            let line = match kind {
                ChangeKind::Switch => format!(
                    "switch to {}: takes over at iteration {}, when resumed",
                    self.name(next.controller),
                    seg.first
                ),
                _ => format!(
                    "set {}: takes effect at iteration {}, when resumed (revision {})",
                    waiting.pending.request.describe(),
                    seg.first,
                    next.revision
                ),
            };
            self.take(link, waiting, &next, progress, &line)?;
            *seg = Segment {
                hold: true,
                carry: seg.carry || kind == ChangeKind::Switch,
                ..next
            };
            return Ok(None);
        }
        link.cut(run, 0)?;
        self.waiting = Some(waiting);
        self.boundary(run, seg, last, link, progress)
    }

    /// A request judged: refused (answered here, `None`), or what it would
    /// change.
    fn judge(&self, pending: Pending, seg: &Segment) -> Option<Waiting> {
        let request = pending.request.clone();
        let (kind, next, revised, unchecked) = match request {
            Request::Set {
                settings,
                unchecked,
            } => match self.validate(&settings, unchecked) {
                Ok(revised) => {
                    let next = Segment {
                        revision: self.revision + 1,
                        ..*seg
                    };
                    (ChangeKind::Set, next, Some(revised), unchecked)
                }
                Err(why) => {
                    pending.answer(false, &why);
                    return None;
                }
            },
            Request::Switch { controller } => {
                let names: Vec<&str> = self
                    .scenario
                    .controllers
                    .iter()
                    .map(|c| c.name.as_str())
                    .collect();
                let Some(index) = names.iter().position(|n| *n == controller) else {
                    pending.answer(
                        false,
                        &format!(
                            "refused: no controller {controller:?} in {}: expected one of {}",
                            self.scenario.file.display(),
                            names.join(", ")
                        ),
                    );
                    return None;
                };
                if index as u32 == seg.controller {
                    pending.answer(
                        false,
                        &format!("refused: {controller} is the controller in force"),
                    );
                    return None;
                }
                let next = Segment {
                    controller: index as u32,
                    ..*seg
                };
                (ChangeKind::Switch, next, None, false)
            }
            Request::Hold if seg.hold => {
                pending.answer(
                    false,
                    &format!(
                        "refused: the cell is held already (iteration {} follows the resume)",
                        seg.first
                    ),
                );
                return None;
            }
            Request::Hold => (
                ChangeKind::Hold,
                Segment { hold: true, ..*seg },
                None,
                false,
            ),
            Request::Resume if !seg.hold => {
                pending.answer(false, "refused: the cell is not held");
                return None;
            }
            Request::Resume => (
                ChangeKind::Resume,
                Segment {
                    hold: false,
                    carry: true,
                    ..*seg
                },
                None,
                false,
            ),
        };
        Some(Waiting {
            pending,
            kind,
            next,
            revised,
            unchecked,
        })
    }

    /// A change waiting for its boundary: once the plant names the last
    /// iteration of this run, every role is told to end there, the change is
    /// published and answered, and the next run is returned.
    fn boundary(
        &mut self,
        run: u32,
        seg: &Segment,
        last: u32,
        link: &mut ControlLink,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Option<Segment>, SuperviseError> {
        let plant = link.status(Role::Plant).filter(|s| s.run == run);
        let named = plant.and_then(|s| match s.state {
            _ if s.ends_after > 0 => Some(s.ends_after),
            // The run ended before the plant took the cut.
            RoleState::Finished => Some(last),
            _ => None,
        });
        // Until the plant names it (a plant that dies or hangs meanwhile is the
        // health checks' finding, and the change's answer is then "no answer").
        let Some(k) = named else {
            return Ok(None);
        };
        let Some(mut w) = self.waiting.take() else {
            return Ok(None);
        };
        if k >= last {
            w.pending.answer(
                false,
                &format!(
                    "refused: {}'s run ends with iteration {k}: no iteration of it is left to change",
                    self.name(seg.controller)
                ),
            );
            return Ok(None);
        }
        link.cut(run, k)?;
        w.next.first = k + 1;
        w.next.carry = true;
        let next = w.next;
        let line = match w.kind {
            ChangeKind::Set => format!(
                "set {}: takes effect at iteration {} (revision {})",
                w.pending.request.describe(),
                k + 1,
                next.revision
            ),
            ChangeKind::Switch => format!(
                "switch from {} to {}: takes over at iteration {}",
                self.name(seg.controller),
                self.name(next.controller),
                k + 1
            ),
            _ => format!(
                "held after iteration {k}: the robot is kept at the path's start; `deltacell resume {}` goes on at iteration {}",
                self.scenario.name,
                k + 1
            ),
        };
        self.take(link, w, &next, progress, &line)?;
        Ok(Some(next))
    }

    /// A change in force: the settings and revision kept, published for every
    /// role, reported, answered.
    fn take(
        &mut self,
        link: &mut ControlLink,
        w: Waiting,
        next: &Segment,
        progress: &mut dyn FnMut(Progress),
        line: &str,
    ) -> Result<(), SuperviseError> {
        if let Some((settings, scenario)) = w.revised {
            self.settings = settings;
            self.scenario = scenario;
        }
        self.revision = next.revision;
        let change = w.pending.request.describe();
        self.record(link, w.kind, next, &change, w.unchecked, progress, line)?;
        w.pending.answer(true, line);
        Ok(())
    }

    /// Publishes the change (`supervisor/parameters`) and reports it.
    #[allow(clippy::too_many_arguments)] // one call site each; a struct would only rename them
    fn record(
        &mut self,
        link: &mut ControlLink,
        kind: ChangeKind,
        next: &Segment,
        change: &str,
        unchecked: bool,
        progress: &mut dyn FnMut(Progress),
        line: &str,
    ) -> Result<(), SuperviseError> {
        self.seq += 1;
        let mut p = Parameters {
            seq: self.seq,
            time_ns: monotonic_ns(),
            revision: self.revision,
            kind,
            from_iteration: next.first,
            controller: next.controller,
            unchecked: u32::from(unchecked),
            ..Parameters::default()
        };
        p.set_change(change);
        // validate() refused settings that do not fit.
        let _ = p.set_settings(&self.settings_text(&self.settings));
        link.publish_parameters(p)?;
        progress(Progress::Change {
            kind: kind.name().to_string(),
            change: change.to_string(),
            revision: self.revision,
            from_iteration: next.first,
            controller: self.name(next.controller),
            answer: line.to_string(),
        });
        Ok(())
    }

    /// The settings after `given`, and the scenario they make: each a key a
    /// running cell may change, valid as `--set` is, within the theorem's
    /// conditions for a model-based ILC unless `unchecked`.
    fn validate(
        &self,
        given: &[String],
        unchecked: bool,
    ) -> Result<(Vec<Setting>, Scenario), String> {
        if given.is_empty() {
            return Err("refused: expected KEY=VALUE, e.g. controller.mbilc.kp=750".into());
        }
        let mut all = self.settings.clone();
        for text in given {
            let s: Setting = text
                .parse()
                .map_err(|e: deltacell_config::SettingError| format!("refused: {text}: {e}"))?;
            live_key(&s.key).map_err(|e| format!("refused: {e}"))?;
            all.retain(|o| o.key != s.key);
            all.push(s);
        }
        let text = self.settings_text(&all);
        if text.len() > deltacell_msgs::SETTINGS_LEN {
            return Err(format!(
                "refused: the operator's settings would take {} bytes, more than {}: stop the cell and put them in its config",
                text.len(),
                deltacell_msgs::SETTINGS_LEN
            ));
        }
        let revised = self
            .base
            .revised(&text)
            .map_err(|e| format!("refused: {e}"))?;
        if !unchecked {
            self.scenario
                .check_gain_change(&revised)
                .map_err(|e| format!("refused: {e}"))?;
        }
        Ok((all, revised))
    }

    fn settings_text(&self, all: &[Setting]) -> String {
        all.iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join("\n")
    }

    fn name(&self, controller: u32) -> String {
        self.scenario
            .controllers
            .get(controller as usize)
            .map_or_else(|| controller.to_string(), |c| c.name.clone())
    }
}
