; The classic Tiger (Kaelbling, Littman and Cassandra 1998) as DESPOT and SARSOP use it:
; opening a door pays +10 or -100 and resets the tiger; nothing ever ends the episode, so
; run it with a step limit (popddl run ... --max-steps 90).
(define (domain tiger-classic)
  (:requirements :strips :typing :probabilistic-effects :conditional-effects :fluents :pomdp)
  (:types door)
  (:constants d_left d_right - door)
  (:predicates (tiger-at ?d - door))
  (:observables (obs-hear ?d - door))
  (:functions (total-reward))

  (:action listen
    :parameters ()
    :precondition (and)
    :effect (decrease (total-reward) 1))

  (:action open
    :parameters (?d - door)
    :precondition (and)
    :effect (and
      (when (tiger-at ?d) (decrease (total-reward) 100))
      (when (not (tiger-at ?d)) (increase (total-reward) 10))
      (probabilistic
        0.5 (and (tiger-at d_left) (not (tiger-at d_right)))
        0.5 (and (tiger-at d_right) (not (tiger-at d_left))))))

  ; Listening is 85% accurate.
  (:observation hear-left-tiger
    :last-action listen
    :parameters ()
    :condition (tiger-at d_left)
    :distribution (probabilistic 0.85 (obs-hear d_left) 0.15 (obs-hear d_right)))

  (:observation hear-right-tiger
    :last-action listen
    :parameters ()
    :condition (tiger-at d_right)
    :distribution (probabilistic 0.85 (obs-hear d_right) 0.15 (obs-hear d_left)))

  ; After opening, the observation is uniform noise, as in the classic model.
  (:observation hear-after-open
    :last-action open
    :parameters ()
    :condition (and)
    :distribution (probabilistic 0.5 (obs-hear d_left) 0.5 (obs-hear d_right)))
)
