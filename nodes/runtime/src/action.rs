//! An action server that answers every result request, as rclcpp's does.
//!
//! ros2-client's `AsyncActionServer` answers the first result request it reads for a goal and
//! then never reads that service again. A client whose first request or reply was lost (a
//! reply writer seen before it matched the client's reader, a loaded machine) asks again and
//! waits forever. [`GoalServer`] keeps each ended goal's result for [`RESULT_TIMEOUT_S`]
//! (rcl_action's default `result_timeout`) and answers every request for it: requests for a
//! running goal wait and are all answered when it ends, a request for a goal it does not know
//! is answered at once with status UNKNOWN (as rclcpp does).
//!
//! [`GoalBook`] is the bookkeeping (tested without DDS); [`GoalServer`] puts it on the five
//! DDS entities of an action (`_action/send_goal`, `cancel_goal`, `get_result`, `feedback`,
//! `status`) that ros2-client creates with ROS 2's names and types.

use std::{
    collections::BTreeMap,
    future::Future,
    pin::pin,
    sync::Mutex,
    task::{Context, Poll},
};

use anyhow::{anyhow, Context as _};
use ros2_client::{
    action::{
        CancelGoalRequest, CancelGoalResponse, GetResultRequest, GetResultResponse, GoalId,
        GoalInfo, GoalStatusEnum, SendGoalRequest, SendGoalResponse,
    },
    action_msgs::{CancelGoalResponseEnum, GoalStatus, GoalStatusArray},
    builtin_interfaces::Time as RosTime,
    RmwRequestId,
};
use serde::{Deserialize, Serialize};

use crate::{node::Wire, time::Clock};

/// How long an ended goal's result stays available to result requests (rcl_action's default).
pub const RESULT_TIMEOUT_S: f64 = 900.0;

/// How a goal ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GoalEnd {
    Succeeded,
    Aborted,
    Canceled,
}

impl GoalEnd {
    fn status(self) -> GoalStatusEnum {
        match self {
            GoalEnd::Succeeded => GoalStatusEnum::Succeeded,
            GoalEnd::Aborted => GoalStatusEnum::Aborted,
            GoalEnd::Canceled => GoalStatusEnum::Canceled,
        }
    }
}

fn is_terminal(s: GoalStatusEnum) -> bool {
    matches!(
        s,
        GoalStatusEnum::Succeeded | GoalStatusEnum::Aborted | GoalStatusEnum::Canceled
    )
}

/// What the book knows of one accepted goal.
#[derive(Debug)]
struct GoalRecord<Q, R> {
    accepted: RosTime,
    status: GoalStatusEnum,
    /// Set once the goal ended.
    result: Option<R>,
    ended_at_s: Option<f64>,
    /// Result requests that arrived while the goal ran.
    waiting: Vec<Q>,
}

/// Why a goal operation was refused.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum GoalError {
    #[error("goal {0} is not known to this server")]
    Unknown(String),
    #[error("goal {0} was accepted already")]
    AlreadyAccepted(String),
    #[error("goal {0} has ended already")]
    Ended(String),
}

fn id_text(id: &GoalId) -> String {
    id.uuid.as_simple().to_string()
}

/// The goals of one action server and the result requests waiting on them. `Q` is the request
/// identity replies are addressed to (`RmwRequestId` on DDS).
#[derive(Debug)]
pub struct GoalBook<Q, R> {
    goals: BTreeMap<GoalId, GoalRecord<Q, R>>,
    result_timeout_s: f64,
}

impl<Q: Clone, R: Clone + Default> GoalBook<Q, R> {
    pub fn new(result_timeout_s: f64) -> Self {
        GoalBook {
            goals: BTreeMap::new(),
            result_timeout_s,
        }
    }

    /// Records an accepted goal; it is executing from now on.
    pub fn accept(&mut self, id: GoalId, stamp: RosTime) -> Result<(), GoalError> {
        if self.goals.contains_key(&id) {
            return Err(GoalError::AlreadyAccepted(id_text(&id)));
        }
        self.goals.insert(
            id,
            GoalRecord {
                accepted: stamp,
                status: GoalStatusEnum::Executing,
                result: None,
                ended_at_s: None,
                waiting: Vec::new(),
            },
        );
        Ok(())
    }

    /// A result request: the answer now (the goal ended, or is unknown), or `None` when it
    /// waits for the goal to end.
    pub fn result_requested(&mut self, id: GoalId, request: Q) -> Option<GetResultResponse<R>> {
        match self.goals.get_mut(&id) {
            None => Some(GetResultResponse {
                status: GoalStatusEnum::Unknown,
                result: R::default(),
            }),
            Some(g) => match &g.result {
                Some(r) => Some(GetResultResponse {
                    status: g.status,
                    result: r.clone(),
                }),
                None => {
                    g.waiting.push(request);
                    None
                }
            },
        }
    }

    /// Ends a running goal; returns the requests waiting for its result, to be answered with
    /// [`Self::result_of`].
    pub fn end(
        &mut self,
        id: GoalId,
        end: GoalEnd,
        result: R,
        now_s: f64,
    ) -> Result<Vec<Q>, GoalError> {
        let g = self
            .goals
            .get_mut(&id)
            .ok_or_else(|| GoalError::Unknown(id_text(&id)))?;
        if is_terminal(g.status) {
            return Err(GoalError::Ended(id_text(&id)));
        }
        g.status = end.status();
        g.result = Some(result);
        g.ended_at_s = Some(now_s);
        Ok(std::mem::take(&mut g.waiting))
    }

    /// The answer to a result request for an ended goal.
    pub fn result_of(&self, id: &GoalId) -> Option<GetResultResponse<R>> {
        let g = self.goals.get(id)?;
        g.result.as_ref().map(|r| GetResultResponse {
            status: g.status,
            result: r.clone(),
        })
    }

    /// The running goals a cancel request names (rcl_action's rules: zero id and zero stamp:
    /// all; zero id: all accepted at or before the stamp; an id: that goal, plus with a stamp
    /// all accepted at or before it), or the error code to answer at once.
    pub fn cancel_candidates(
        &self,
        info: &GoalInfo,
    ) -> Result<Vec<GoalId>, CancelGoalResponseEnum> {
        let all = info.goal_id == GoalId::ZERO && info.stamp == RosTime::ZERO;
        let before = (info.stamp != RosTime::ZERO).then_some(info.stamp);
        if info.goal_id != GoalId::ZERO && !all {
            match self.goals.get(&info.goal_id) {
                None if before.is_none() => return Err(CancelGoalResponseEnum::UnknownGoal),
                Some(g) if is_terminal(g.status) && before.is_none() => {
                    return Err(CancelGoalResponseEnum::GoalTerminated)
                }
                _ => {}
            }
        }
        let named: Vec<GoalId> = self
            .goals
            .iter()
            .filter(|(_, g)| !is_terminal(g.status) && g.status != GoalStatusEnum::Canceling)
            .filter(|(id, g)| {
                all || **id == info.goal_id || before.is_some_and(|b| g.accepted <= b)
            })
            .map(|(id, _)| *id)
            .collect();
        if named.is_empty() {
            Err(CancelGoalResponseEnum::Rejected)
        } else {
            Ok(named)
        }
    }

    /// Marks goals the server agreed to cancel as CANCELING; their infos for the response.
    pub fn start_canceling(&mut self, ids: &[GoalId]) -> Vec<GoalInfo> {
        ids.iter()
            .filter_map(|id| {
                let g = self.goals.get_mut(id)?;
                if is_terminal(g.status) {
                    return None;
                }
                g.status = GoalStatusEnum::Canceling;
                Some(GoalInfo {
                    goal_id: *id,
                    stamp: g.accepted,
                })
            })
            .collect()
    }

    /// Forgets goals that ended more than the result timeout ago.
    pub fn expire(&mut self, now_s: f64) {
        let timeout_s = self.result_timeout_s;
        self.goals
            .retain(|_, g| g.ended_at_s.is_none_or(|t| now_s - t <= timeout_s));
    }

    /// `_action/status`: every goal the book holds.
    pub fn status_array(&self) -> GoalStatusArray {
        GoalStatusArray {
            status_list: self
                .goals
                .iter()
                .map(|(id, g)| GoalStatus {
                    goal_info: GoalInfo {
                        goal_id: *id,
                        stamp: g.accepted,
                    },
                    status: g.status,
                })
                .collect(),
        }
    }

    pub fn status_of(&self, id: &GoalId) -> Option<GoalStatusEnum> {
        self.goals.get(id).map(|g| g.status)
    }
}

/// A goal a client sent; [`GoalServer::accept`] or [`GoalServer::reject`] it.
#[derive(Debug)]
pub struct NewGoal<G> {
    pub id: GoalId,
    pub goal: G,
    request: RmwRequestId,
}

/// A cancel request naming running goals; answer it with [`GoalServer::answer_cancel`].
#[derive(Debug)]
pub struct CancelRequest {
    /// The running goals the request names (never empty: requests naming none are answered
    /// by the server itself).
    pub goals: Vec<GoalId>,
    request: RmwRequestId,
}

/// What the application must decide.
#[derive(Debug)]
pub enum ActionRequest<G> {
    Goal(NewGoal<G>),
    Cancel(CancelRequest),
}

/// `action_msgs/srv/CancelGoal_Request` in its wire form: ros2-client keeps the field of its
/// own type private, so the request is read through CDR.
#[derive(Serialize, Deserialize)]
struct CancelGoalWire {
    goal_info: GoalInfo,
}

fn cancel_info(request: &CancelGoalRequest) -> anyhow::Result<GoalInfo> {
    let bytes = cdr_encoding::to_vec::<_, byteorder::LittleEndian>(request)
        .map_err(|e| anyhow!("cannot encode a cancel request: {e}"))?;
    let (wire, _) = cdr_encoding::from_bytes::<CancelGoalWire, byteorder::LittleEndian>(&bytes)
        .map_err(|e| anyhow!("cannot decode a cancel request: {e}"))?;
    Ok(wire.goal_info)
}

type Inner<G, R, F> = ros2_client::ActionServer<Wire<G>, Wire<R>, Wire<F>>;

/// A ROS 2 action server (see the module docs). Every method takes `&self`, so one server can
/// be shared by the futures of a node's loop.
pub struct GoalServer<G, R, F>
where
    G: msgs::RosMessage,
    R: msgs::RosMessage,
    F: msgs::RosMessage,
{
    inner: Mutex<Inner<G, R, F>>,
    book: Mutex<GoalBook<RmwRequestId, Wire<R>>>,
    clock: Clock,
}

/// Polls a request future once. rustdds keeps the waker the poll registered on the reader
/// after the future is dropped, so the task is woken when a request arrives.
fn poll_once<T>(future: impl Future<Output = T>, cx: &mut Context<'_>) -> Poll<T> {
    pin!(future).poll(cx)
}

impl<G, R, F> GoalServer<G, R, F>
where
    G: msgs::RosMessage,
    R: msgs::RosMessage + Default,
    F: msgs::RosMessage,
{
    pub fn new(inner: Inner<G, R, F>, clock: Clock) -> Self {
        GoalServer {
            inner: Mutex::new(inner),
            book: Mutex::new(GoalBook::new(RESULT_TIMEOUT_S)),
            clock,
        }
    }

    fn stamp(&self) -> RosTime {
        let t = self.clock.now();
        RosTime::from_nanos(i64::from(t.sec) * 1_000_000_000 + i64::from(t.nanosec))
    }

    /// The next goal or cancel request. Result requests are answered meanwhile.
    pub async fn next(&self) -> anyhow::Result<ActionRequest<G>> {
        std::future::poll_fn(|cx| self.poll_next(cx)).await
    }

    fn poll_next(&self, cx: &mut Context<'_>) -> Poll<anyhow::Result<ActionRequest<G>>> {
        let mut inner = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            match poll_once(inner.result_server().async_receive_request(), cx) {
                Poll::Ready(Ok((request, GetResultRequest { goal_id }))) => {
                    let answer = self
                        .book
                        .lock()
                        .unwrap_or_else(|p| p.into_inner())
                        .result_requested(goal_id, request);
                    if let Some(answer) = answer {
                        if let Err(e) = inner.send_result(request, answer) {
                            log::warn!("answering a result request failed: {e:?}");
                        }
                    }
                    continue;
                }
                Poll::Ready(Err(e)) => {
                    return Poll::Ready(Err(anyhow!("reading a result request: {e:?}")))
                }
                Poll::Pending => {}
            }
            match poll_once(inner.cancel_server().async_receive_request(), cx) {
                Poll::Ready(Ok((request, cancel))) => {
                    let info = match cancel_info(&cancel) {
                        Ok(info) => info,
                        Err(e) => return Poll::Ready(Err(e)),
                    };
                    let candidates = self
                        .book
                        .lock()
                        .unwrap_or_else(|p| p.into_inner())
                        .cancel_candidates(&info);
                    match candidates {
                        Ok(goals) => {
                            return Poll::Ready(Ok(ActionRequest::Cancel(CancelRequest {
                                goals,
                                request,
                            })))
                        }
                        Err(code) => {
                            let response = CancelGoalResponse {
                                return_code: code,
                                goals_canceling: Vec::new(),
                            };
                            if let Err(e) = inner.send_cancel_response(request, response) {
                                log::warn!("answering a cancel request failed: {e:?}");
                            }
                            continue;
                        }
                    }
                }
                Poll::Ready(Err(e)) => {
                    return Poll::Ready(Err(anyhow!("reading a cancel request: {e:?}")))
                }
                Poll::Pending => {}
            }
            return match poll_once(inner.goal_server().async_receive_request(), cx) {
                Poll::Ready(Ok((request, SendGoalRequest { goal_id, goal }))) => {
                    Poll::Ready(Ok(ActionRequest::Goal(NewGoal {
                        id: goal_id,
                        goal: goal.0,
                        request,
                    })))
                }
                Poll::Ready(Err(e)) => Poll::Ready(Err(anyhow!("reading a goal request: {e:?}"))),
                Poll::Pending => Poll::Pending,
            };
        }
    }

    fn publish_status(&self, inner: &Inner<G, R, F>, book: &GoalBook<RmwRequestId, Wire<R>>) {
        if let Err(e) = inner.send_goal_statuses(book.status_array()) {
            log::warn!("publishing the action status failed: {e:?}");
        }
    }

    /// Accepts a goal; it is executing from now on. Returns its id.
    pub fn accept(&self, goal: NewGoal<G>) -> anyhow::Result<GoalId> {
        let stamp = self.stamp();
        let inner = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        let mut book = self.book.lock().unwrap_or_else(|p| p.into_inner());
        book.expire(self.clock.now_secs());
        book.accept(goal.id, stamp)?;
        self.publish_status(&inner, &book);
        inner
            .send_goal_response(
                goal.request,
                SendGoalResponse {
                    accepted: true,
                    stamp,
                },
            )
            .map_err(|e| anyhow!("answering a goal request failed: {e:?}"))?;
        Ok(goal.id)
    }

    /// Rejects a goal.
    pub fn reject(&self, goal: NewGoal<G>) -> anyhow::Result<()> {
        let inner = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        inner
            .send_goal_response(
                goal.request,
                SendGoalResponse {
                    accepted: false,
                    stamp: self.stamp(),
                },
            )
            .map_err(|e| anyhow!("answering a goal request failed: {e:?}"))
    }

    /// Feedback of a running goal.
    pub fn feedback(&self, id: GoalId, feedback: F) -> anyhow::Result<()> {
        let inner = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        inner
            .send_feedback(id, Wire(feedback))
            .map_err(|e| anyhow!("publishing feedback failed: {e:?}"))
    }

    /// Ends a goal: answers every result request waiting for it and keeps the result for
    /// later ones.
    pub fn finish(&self, id: GoalId, end: GoalEnd, result: R) -> anyhow::Result<()> {
        let inner = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        let mut book = self.book.lock().unwrap_or_else(|p| p.into_inner());
        let waiting = book
            .end(id, end, Wire(result), self.clock.now_secs())
            .context("ending a goal")?;
        self.publish_status(&inner, &book);
        let answer = book
            .result_of(&id)
            .expect("a goal that just ended has a result");
        for request in waiting {
            inner
                .send_result(request, answer.clone())
                .map_err(|e| anyhow!("answering a result request failed: {e:?}"))?;
        }
        Ok(())
    }

    /// Answers a cancel request: the goals in `canceling` (a subset of `request.goals`) go to
    /// CANCELING and must still be ended with [`Self::finish`]; none means the request is
    /// rejected.
    pub fn answer_cancel(
        &self,
        request: CancelRequest,
        canceling: &[GoalId],
    ) -> anyhow::Result<()> {
        let inner = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        let mut book = self.book.lock().unwrap_or_else(|p| p.into_inner());
        let agreed: Vec<GoalId> = canceling
            .iter()
            .copied()
            .filter(|id| request.goals.contains(id))
            .collect();
        let goals_canceling = book.start_canceling(&agreed);
        if !goals_canceling.is_empty() {
            self.publish_status(&inner, &book);
        }
        let response = CancelGoalResponse {
            return_code: if goals_canceling.is_empty() {
                CancelGoalResponseEnum::Rejected
            } else {
                CancelGoalResponseEnum::None
            },
            goals_canceling,
        };
        inner
            .send_cancel_response(request.request, response)
            .map_err(|e| anyhow!("answering a cancel request failed: {e:?}"))
    }

    /// The status of a goal this server holds.
    pub fn status_of(&self, id: &GoalId) -> Option<GoalStatusEnum> {
        self.book
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .status_of(id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(n: u8) -> GoalId {
        let mut g = GoalId::ZERO;
        let mut bytes = *g.uuid.as_bytes();
        bytes[15] = n;
        g.uuid = uuid::Uuid::from_bytes(bytes);
        g
    }

    fn at(s: i64) -> RosTime {
        RosTime::from_nanos(s * 1_000_000_000)
    }

    type Book = GoalBook<u32, String>;

    #[test]
    fn every_result_request_is_answered_before_and_after_the_goal_ends() {
        let mut book = Book::new(RESULT_TIMEOUT_S);
        book.accept(id(1), at(10)).unwrap();
        assert!(book.result_requested(id(1), 7).is_none());
        assert!(book.result_requested(id(1), 8).is_none());
        let waiting = book
            .end(id(1), GoalEnd::Succeeded, "done".into(), 12.0)
            .unwrap();
        assert_eq!(waiting, vec![7, 8]);
        let late = book.result_requested(id(1), 9).expect("answered at once");
        assert_eq!(late.status, GoalStatusEnum::Succeeded);
        assert_eq!(late.result, "done");
        // And again: a client that lost a reply asks again and is answered again.
        assert_eq!(book.result_requested(id(1), 10).unwrap().result, "done");
    }

    #[test]
    fn unknown_goal_result_is_status_unknown_and_a_goal_ends_once() {
        let mut book = Book::new(RESULT_TIMEOUT_S);
        let r = book.result_requested(id(3), 1).unwrap();
        assert_eq!(r.status, GoalStatusEnum::Unknown);
        book.accept(id(3), at(1)).unwrap();
        assert!(matches!(
            book.accept(id(3), at(2)),
            Err(GoalError::AlreadyAccepted(_))
        ));
        book.end(id(3), GoalEnd::Aborted, "no".into(), 2.0).unwrap();
        assert!(matches!(
            book.end(id(3), GoalEnd::Succeeded, "yes".into(), 3.0),
            Err(GoalError::Ended(_))
        ));
        assert_eq!(
            book.result_of(&id(3)).unwrap().status,
            GoalStatusEnum::Aborted
        );
        assert!(matches!(
            book.end(id(4), GoalEnd::Succeeded, String::new(), 3.0),
            Err(GoalError::Unknown(_))
        ));
    }

    #[test]
    fn results_expire_after_the_result_timeout() {
        let mut book = Book::new(5.0);
        book.accept(id(1), at(0)).unwrap();
        book.accept(id(2), at(0)).unwrap();
        book.end(id(1), GoalEnd::Succeeded, "a".into(), 10.0)
            .unwrap();
        book.expire(15.0);
        assert!(book.result_of(&id(1)).is_some());
        book.expire(15.1);
        assert!(book.result_of(&id(1)).is_none());
        assert_eq!(
            book.status_of(&id(2)),
            Some(GoalStatusEnum::Executing),
            "running goals stay"
        );
        assert_eq!(book.status_array().status_list.len(), 1);
    }

    #[test]
    fn cancel_requests_follow_rcl_action_rules() {
        let mut book = Book::new(RESULT_TIMEOUT_S);
        book.accept(id(1), at(10)).unwrap();
        book.accept(id(2), at(20)).unwrap();
        book.accept(id(3), at(30)).unwrap();
        book.end(id(3), GoalEnd::Succeeded, String::new(), 31.0)
            .unwrap();
        let info = |g: GoalId, s: RosTime| GoalInfo {
            goal_id: g,
            stamp: s,
        };
        assert_eq!(
            book.cancel_candidates(&info(GoalId::ZERO, RosTime::ZERO)),
            Ok(vec![id(1), id(2)])
        );
        assert_eq!(
            book.cancel_candidates(&info(GoalId::ZERO, at(15))),
            Ok(vec![id(1)])
        );
        assert_eq!(
            book.cancel_candidates(&info(id(2), RosTime::ZERO)),
            Ok(vec![id(2)])
        );
        assert_eq!(
            book.cancel_candidates(&info(id(2), at(10))),
            Ok(vec![id(1), id(2)])
        );
        assert_eq!(
            book.cancel_candidates(&info(id(9), RosTime::ZERO)),
            Err(CancelGoalResponseEnum::UnknownGoal)
        );
        assert_eq!(
            book.cancel_candidates(&info(id(3), RosTime::ZERO)),
            Err(CancelGoalResponseEnum::GoalTerminated)
        );
        assert_eq!(
            book.cancel_candidates(&info(GoalId::ZERO, at(5))),
            Err(CancelGoalResponseEnum::Rejected)
        );
        let canceling = book.start_canceling(&[id(2), id(3)]);
        assert_eq!(
            canceling.len(),
            1,
            "an ended goal does not go back to CANCELING"
        );
        assert_eq!(canceling[0].goal_id, id(2));
        assert_eq!(canceling[0].stamp, at(20));
        assert_eq!(book.status_of(&id(2)), Some(GoalStatusEnum::Canceling));
        // A goal already canceling is not named again; it can still end.
        assert_eq!(
            book.cancel_candidates(&info(id(2), RosTime::ZERO)),
            Err(CancelGoalResponseEnum::Rejected)
        );
        assert!(book
            .end(id(2), GoalEnd::Canceled, String::new(), 40.0)
            .is_ok());
    }

    #[test]
    fn a_cancel_request_is_read_in_its_wire_form() {
        let wire = CancelGoalWire {
            goal_info: GoalInfo {
                goal_id: id(5),
                stamp: at(7),
            },
        };
        let bytes = cdr_encoding::to_vec::<_, byteorder::LittleEndian>(&wire).unwrap();
        let (request, _) =
            cdr_encoding::from_bytes::<CancelGoalRequest, byteorder::LittleEndian>(&bytes).unwrap();
        let info = cancel_info(&request).unwrap();
        assert_eq!(info.goal_id, id(5));
        assert_eq!(info.stamp, at(7));
    }
}
