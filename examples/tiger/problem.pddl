; The paper's Tiger problem: no :init, so the simulator draws the true state from the
; initial belief (tiger behind either door with probability 1/2).
(define (problem tiger-doors-instance)
  (:domain tiger-doors-pomdp)

  (:objects
    ;; the doors are the domain constants d_left and d_right
  )

  (:init-belief
    ;; one factor: where the tiger is
    (joint 0.5 (and (tiger-at d_left) (not (tiger-at d_right))))
    (joint 0.5 (and (not (tiger-at d_left)) (tiger-at d_right)))
  )

  (:goal
    ;; opening a door ends the episode
    (last-action act_open)
  )

  (:metric maximize (total-reward))
)
