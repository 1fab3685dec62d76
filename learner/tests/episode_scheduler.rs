//! The episode scheduler's contract: the batch is the index-ordered prefix whatever
//! the arrival order, stale and duplicate results are dropped, lost and late
//! workers' episodes go to others, and local workers never wait past their batch.
use std::sync::Arc;
use std::time::Duration;

use metapolicy_common::rollout::Trajectory;
use metapolicy_learner::scheduler::{EpisodeAssignment, EpisodeScheduler, Submission};

/// A trajectory of `len` steps whose first reward tags it with `episode`.
fn traj(episode: u64, len: usize) -> Trajectory {
    let mut rewards = vec![0.0; len];
    rewards[0] = episode as f64;
    Trajectory {
        obs_dim: 1,
        observations: vec![0.0; len],
        choices: vec![0; len],
        rewards,
        ..Default::default()
    }
}

/// The scheduler's next assignment for `worker`, waited for on this thread.
fn next(s: &EpisodeScheduler, worker: u64) -> Option<EpisodeAssignment> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
        .block_on(s.next_assignment(worker))
}

/// As [`next`], but `None` after `limit` (so a wake-up that never comes fails the
/// test instead of hanging it).
fn next_within(s: &EpisodeScheduler, worker: u64, limit: Duration) -> Option<EpisodeAssignment> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
        .block_on(async { tokio::time::timeout(limit, s.next_assignment(worker)).await })
        .ok()
        .flatten()
}

fn tags(batch: &[Trajectory]) -> Vec<u64> {
    batch.iter().map(|t| t.rewards[0] as u64).collect()
}

#[test]
fn the_batch_is_the_index_ordered_prefix_whatever_the_arrival_order() {
    let s = EpisodeScheduler::new(Duration::from_secs(60));
    s.begin_iteration(0, 0, Arc::new(vec![]), 25);
    let a: Vec<_> = (0..5).map(|w| next(&s, w).unwrap()).collect();
    assert_eq!(
        a.iter().map(|a| a.episode).collect::<Vec<_>>(),
        vec![0, 1, 2, 3, 4]
    );
    // Episodes 4, 2, 3 and 1 arrive first; 0 last. 10 steps each: 0..3 is enough.
    for &e in &[4, 2, 3, 1] {
        assert_eq!(s.submit(&a[e], traj(e as u64, 10)), Submission::Accepted);
    }
    assert_eq!(s.submit(&a[0], traj(0, 10)), Submission::Accepted);
    assert_eq!(
        tags(&s.wait_for_batch(&|| false).unwrap().unwrap()),
        vec![0, 1, 2]
    );
}

#[test]
fn stale_and_duplicate_results_are_dropped() {
    let s = EpisodeScheduler::new(Duration::from_secs(60));
    s.begin_iteration(3, 3, Arc::new(vec![]), 5);
    let a = next(&s, 0).unwrap();
    let old = EpisodeAssignment {
        iteration: 2,
        version: 2,
        ..a.clone()
    };
    assert_eq!(s.submit(&old, traj(9, 5)), Submission::Stale);
    let other_version = EpisodeAssignment {
        version: 7,
        ..a.clone()
    };
    assert_eq!(s.submit(&other_version, traj(9, 5)), Submission::Stale);
    let b = next(&s, 1).unwrap();
    assert_eq!(s.submit(&b, traj(1, 2)), Submission::Accepted);
    assert_eq!(s.submit(&b, traj(99, 2)), Submission::Duplicate);
    assert_eq!(s.submit(&a, traj(0, 5)), Submission::Accepted);
    assert_eq!(
        tags(&s.wait_for_batch(&|| false).unwrap().unwrap()),
        vec![0]
    );
    // After completion everything else is stale.
    assert_eq!(s.submit(&b, traj(1, 2)), Submission::Stale);
}

#[test]
fn a_lost_workers_episode_goes_to_the_next_worker_that_asks() {
    let s = EpisodeScheduler::new(Duration::from_secs(60));
    s.begin_iteration(0, 0, Arc::new(vec![]), 20);
    let lost = next(&s, 7).unwrap();
    let kept = next(&s, 8).unwrap();
    assert_eq!((lost.episode, kept.episode), (0, 1));
    s.worker_lost(7);
    assert!(next(&s, 7).is_none(), "a lost worker gets no more");
    let again = next(&s, 8).unwrap();
    assert_eq!(
        again.episode, 0,
        "the lost episode is handed out again first"
    );
    assert_eq!(next(&s, 8).unwrap().episode, 2);
    s.submit(&kept, traj(1, 10));
    s.submit(&again, traj(0, 10));
    // The lost worker's late answer changes nothing.
    assert_eq!(s.submit(&lost, traj(0, 10)), Submission::Stale);
    assert_eq!(
        tags(&s.wait_for_batch(&|| false).unwrap().unwrap()),
        vec![0, 1]
    );
}

#[test]
fn an_episode_not_back_in_time_is_reassigned_and_the_first_result_wins() {
    let s = EpisodeScheduler::new(Duration::from_millis(20));
    s.begin_iteration(0, 0, Arc::new(vec![]), 10);
    let slow = next(&s, 1).unwrap();
    std::thread::sleep(Duration::from_millis(40));
    let fast = next(&s, 2).unwrap();
    assert_eq!(
        fast.episode, slow.episode,
        "the overdue episode is reassigned"
    );
    assert_eq!(s.submit(&slow, traj(0, 10)), Submission::Accepted);
    assert_eq!(s.submit(&fast, traj(0, 10)), Submission::Stale);
    assert_eq!(
        tags(&s.wait_for_batch(&|| false).unwrap().unwrap()),
        vec![0]
    );
}

#[test]
fn try_next_assignment_stays_in_its_iteration_and_never_waits() {
    let s = EpisodeScheduler::new(Duration::from_secs(60));
    s.begin_iteration(0, 0, Arc::new(vec![]), 10);
    let first = next(&s, 1).unwrap();
    let second = s.try_next_assignment(1, &first).unwrap();
    assert_eq!((first.episode, second.episode), (0, 1));
    s.submit(&first, traj(0, 10));
    assert!(
        s.try_next_assignment(1, &first).is_none(),
        "a complete iteration hands out nothing"
    );
    s.begin_iteration(1, 1, Arc::new(vec![]), 10);
    assert!(
        s.try_next_assignment(1, &first).is_none(),
        "nothing of another iteration"
    );
    s.worker_lost(1);
    let other = next(&s, 2).unwrap();
    assert!(
        s.try_next_assignment(1, &other).is_none(),
        "nothing for a lost worker"
    );
}

#[test]
fn close_releases_waiting_workers() {
    let s = EpisodeScheduler::new(Duration::from_secs(60));
    let waiter = {
        let s = s.clone();
        std::thread::spawn(move || next(&s, 0))
    };
    std::thread::sleep(Duration::from_millis(20));
    s.close();
    assert!(waiter.join().unwrap().is_none());
}

#[test]
fn a_failure_ends_the_wait_for_a_batch() {
    let s = EpisodeScheduler::new(Duration::from_secs(60));
    s.begin_iteration(0, 0, Arc::new(vec![]), 10);
    s.fail("episode 3: boom".into());
    assert_eq!(
        s.wait_for_batch(&|| false).unwrap_err().to_string(),
        "episode 3: boom"
    );
}

#[test]
fn a_local_worker_gets_episodes_until_the_batch_is_complete_and_never_waits() {
    let s = EpisodeScheduler::new(Duration::from_secs(60));
    assert!(
        s.next_assignment_for_batch(0, &|| false).is_none(),
        "no iteration yet"
    );
    s.begin_iteration(0, 0, Arc::new(vec![]), 20);
    let a = s.next_assignment_for_batch(0, &|| false).unwrap();
    let b = s.next_assignment_for_batch(1, &|| false).unwrap();
    assert_eq!((a.episode, b.episode), (0, 1));
    assert!(
        s.next_assignment_for_batch(0, &|| true).is_none(),
        "a stop ends it"
    );
    s.submit(&a, traj(0, 10));
    s.submit(&b, traj(1, 10));
    assert!(
        s.next_assignment_for_batch(0, &|| false).is_none(),
        "the batch is complete"
    );
    s.begin_iteration(1, 1, Arc::new(vec![]), 20);
    assert_eq!(
        s.next_assignment_for_batch(0, &|| false).unwrap().iteration,
        1
    );
    s.fail("episode 0: boom".into());
    assert!(
        s.next_assignment_for_batch(0, &|| false).is_none(),
        "a failure ends it"
    );
    s.close();
    assert!(s.next_assignment_for_batch(1, &|| false).is_none());
}

#[test]
fn a_thousand_sessions_wait_between_iterations_on_one_thread() {
    let s = EpisodeScheduler::new(Duration::from_secs(60));
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let waiting: Vec<_> = (0..1000)
            .map(|w| {
                let s = s.clone();
                tokio::spawn(async move { s.next_assignment(w).await })
            })
            .collect();
        // Every one is waiting (no iteration yet) before the iteration begins.
        for _ in 0..10 {
            tokio::task::yield_now().await;
        }
        assert!(waiting.iter().all(|h| !h.is_finished()));
        s.begin_iteration(0, 0, Arc::new(vec![]), 1_000_000);
        let mut episodes = Vec::new();
        for h in waiting {
            episodes.push(h.await.unwrap().unwrap().episode);
        }
        episodes.sort_unstable();
        assert_eq!(episodes, (0..1000).collect::<Vec<u64>>());
    });
}

/// Completes an iteration of episodes of `len` steps (so the scheduler knows the
/// mean length), then begins iteration 1 asking for `episodes` of them.
fn second_iteration_of(s: &EpisodeScheduler, len: usize, episodes: usize) {
    s.begin_iteration(0, 0, Arc::new(vec![]), len);
    let a = s.next_assignment_for_batch(0, &|| false).unwrap();
    s.submit(&a, traj(0, len));
    s.wait_for_batch(&|| false).unwrap().unwrap();
    s.begin_iteration(1, 1, Arc::new(vec![]), len * episodes);
}

#[test]
fn remote_workers_get_no_more_new_episodes_than_the_batch_may_need() {
    let s = EpisodeScheduler::new(Duration::from_secs(60));
    // 40 episodes needed: 40 + 10 + 8 spare may go out, not one more.
    second_iteration_of(&s, 10, 40);
    let out: Vec<_> = (0..58).map(|w| next(&s, w).unwrap()).collect();
    assert_eq!(out.last().unwrap().episode, 57);
    assert!(
        s.try_next_assignment(99, &out[0]).is_none(),
        "the limit holds"
    );
    // A local worker is not limited (it has a thread, not a queue).
    assert_eq!(
        s.next_assignment_for_batch(0, &|| false).unwrap().episode,
        58
    );
    // Episodes 0..10 back: 30 more needed (so 30 + 7 + 8 may be out beyond the
    // prefix), and 49 are.
    for a in &out[..10] {
        s.submit(a, traj(a.episode, 10));
    }
    assert!(s.try_next_assignment(99, &out[0]).is_none());
    // The batch is exactly the first 40, however many went out.
    for a in &out[10..40] {
        s.submit(a, traj(a.episode, 10));
    }
    let batch = s.wait_for_batch(&|| false).unwrap().unwrap();
    assert_eq!(tags(&batch), (0..40).collect::<Vec<u64>>());
}

#[test]
fn a_worker_waiting_for_room_is_woken_by_a_result() {
    let s = EpisodeScheduler::new(Duration::from_secs(60));
    // Two episodes needed: 2 + 0 + 8 may go out.
    second_iteration_of(&s, 10, 2);
    let out: Vec<_> = (0..10).map(|w| next(&s, w).unwrap()).collect();
    let waiter = {
        let s = s.clone();
        std::thread::spawn(move || next(&s, 50))
    };
    std::thread::sleep(Duration::from_millis(30));
    assert!(!waiter.is_finished(), "no room: it waits");
    // Episode 5 back: the prefix is still empty, two episodes still needed.
    s.submit(&out[5], traj(5, 10));
    std::thread::sleep(Duration::from_millis(30));
    assert!(!waiter.is_finished(), "still no room");
    // Episode 0 back with 5 steps: 15 missing at a mean of 7.5 is two episodes,
    // and 9 are out beyond the prefix for 2 + 8.
    s.submit(&out[0], traj(0, 5));
    assert_eq!(waiter.join().unwrap().unwrap().episode, 10);
}

#[test]
fn a_worker_waiting_for_room_takes_an_episode_whose_holder_is_late() {
    let s = EpisodeScheduler::new(Duration::from_millis(50));
    second_iteration_of(&s, 10, 1);
    let out: Vec<_> = (0..9).map(|w| next(&s, w).unwrap()).collect();
    // Nothing comes back: once the deadline passes, the waiter gets episode 0.
    let again = next_within(&s, 50, Duration::from_secs(10)).expect("woken by the deadline");
    assert_eq!(again.episode, out[0].episode);
    assert_eq!(s.counts().reassigned, 1);
}

#[test]
fn room_for_several_wakes_several_waiters() {
    let s = EpisodeScheduler::new(Duration::from_secs(60));
    // Two episodes of 10 steps needed by the last batch's mean: 10 may go out.
    second_iteration_of(&s, 10, 2);
    let out: Vec<_> = (0..10).map(|w| next(&s, w).unwrap()).collect();
    let waiters: Vec<_> = [50, 51]
        .into_iter()
        .map(|w| {
            let s = s.clone();
            std::thread::spawn(move || next_within(&s, w, Duration::from_secs(10)))
        })
        .collect();
    std::thread::sleep(Duration::from_millis(30));
    // Episode 0 back with 1 step: this iteration's mean (not the last batch's 10)
    // says 19 more episodes, so there is room for both waiters, though one result
    // wakes one of them: it passes the wake-up on.
    s.submit(&out[0], traj(0, 1));
    let mut got: Vec<u64> = waiters
        .into_iter()
        .map(|w| {
            w.join()
                .unwrap()
                .expect("both waiters get an episode")
                .episode
        })
        .collect();
    got.sort_unstable();
    assert_eq!(got, vec![10, 11]);
}
